"""The friction feed-forward: the observer's tangential force cancelled while pressing and sliding.

Without it the frame task alone holds the sliding friction (sponge on the whiteboard, friction
coefficient 0.35 at 10 N), and the tool trails its reference by millimetres; with it the lag is
gone, the normal force is regulated as before and every torque stays within its limit (asserted
per tick by :func:`press_and_slide`).
"""

from functools import lru_cache

import numpy as np
import pytest

from control_scenarios import press_and_slide, window_mean
from scp_wbc.config import ConfigError, from_dict
from scp_wbc.control import ControllerConfig, Reference, WholeBodyController
from scp_wbc.robot import load_robot

ROBOTS = ("iiwa14", "panda")


@lru_cache(maxsize=None)  # the same slide serves several tests
def _slide(robot_name, compensation, friction_max=10.0):
    def edit(cfg):
        cfg.force.friction_compensation = compensation
        cfg.force.friction_max = friction_max

    rec = {}
    f_gt, _, align, fallbacks = press_and_slide(robot_name, "whiteboard", config_edit=edit, record=rec)
    lag = np.asarray(rec["lag"])[500:2000]  # steady sliding: from 0.5 s after the start to the stop
    return lag, np.asarray(rec["friction_force"]), f_gt, align, fallbacks


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_friction_feed_forward_removes_the_sliding_lag(robot_name):
    lag_off, ff_off, f_off, _, fb_off = _slide(robot_name, 0.0)
    lag_on, ff_on, f_on, align, fb_on = _slide(robot_name, 1.0)
    assert fb_off == fb_on == 0
    assert np.mean(lag_off) > 3e-3  # friction makes the tool trail by millimetres
    assert abs(np.mean(lag_on)) < 0.2 * np.mean(lag_off)
    assert np.max(np.abs(lag_on)) < 1.5e-3
    assert np.all(ff_off == 0.0)
    assert 2.0 < np.median(ff_on[500:2000]) < 6.0  # about 0.35 x 10 N of sliding friction
    for f in (f_off, f_on):  # force regulation is unchanged
        assert abs(np.mean(f) - 10.0) < 1.0
        assert np.mean(window_mean(f) > 2.0) > 0.99


def test_friction_feed_forward_is_capped():
    lag_full, *_ = _slide("iiwa14", 1.0)
    lag_cap, ff_cap, *_ = _slide("iiwa14", 1.0, friction_max=1.0)
    lag_off, *_ = _slide("iiwa14", 0.0)
    assert np.max(ff_cap) <= 1.0 + 1e-9
    assert np.max(ff_cap) > 0.99  # the cap bound: the friction exceeds 1 N
    assert np.mean(lag_full) < np.mean(lag_cap) < np.mean(lag_off)


def test_friction_feed_forward_is_off_without_contact():
    """Free space: no contact frame, no force task, so no feed-forward whatever the observer reads."""
    robot = load_robot("iiwa14")
    cfg = ControllerConfig()
    cfg.force.friction_compensation = 1.0
    ctrl = WholeBodyController(robot, cfg)
    q = robot.q_home.copy()
    ctrl.reset(q)
    ctrl.estimator.wrench[:3] = [5.0, -3.0, 2.0]  # as if the observer read a force
    ref = Reference(pose=robot.frame_pose(q))
    _, status = ctrl.update(q, np.zeros(robot.n), None, ref, None)
    assert status.friction_force == 0.0 and not status.fallback


def test_friction_keys_are_checked():
    cfg = from_dict(ControllerConfig, {"force": {"friction_compensation": 0.5, "friction_max": 4.0}}, "task.yaml")
    assert (cfg.force.friction_compensation, cfg.force.friction_max) == (0.5, 4.0)
    assert ControllerConfig().force.friction_compensation == 1.0  # on by default
    for bad in ({"friction_compensation": 1.5}, {"friction_compensation": -0.1}, {"friction_max": -1.0}):
        with pytest.raises(ConfigError, match="friction"):
            from_dict(ControllerConfig, {"force": bad}, "task.yaml")
