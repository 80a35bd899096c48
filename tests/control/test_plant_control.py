"""The controller on the MuJoCo plant: convergence, pressing while sliding, force estimation.

The MuJoCo ground-truth contact force of the box-shaped sponge has single-tick dropouts when a
corner contact of the pad flickers (the robot does not feel them: the pad spring filters them).
Force figures are therefore compared at 100 Hz (means over 10 ms windows), the rate at which
forces are recorded and used by the rest of the system.
"""

import numpy as np
import pinocchio as pin
import pytest

from control_scenarios import make_plant, press_and_slide, start_at, surface_pose, window_mean
from scp_wbc.control import ControllerConfig, ContactFrame, Reference, WholeBodyController
from scp_wbc.sim.plant import PlantMismatch

ROBOTS = ("iiwa14", "panda")


def _only(cfg: ControllerConfig, task: str) -> ControllerConfig:
    cfg.frame.active = task == "frame"
    cfg.normal_alignment.active = task == "normal_alignment"
    cfg.posture.active = task == "posture"
    cfg.force.active = False
    return cfg


def _offset_target(T0):
    T = T0.copy()
    d = np.array([0.03, -0.03, 0.025])
    T[:3, 3] += 0.05 * d / np.linalg.norm(d)
    axis = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    T[:3, :3] = T0[:3, :3] @ pin.exp3(np.deg2rad(20.0) * axis)
    return T


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_frame_task_alone_converges(robot_name):
    robot, task, plant = make_plant(robot_name, "whiteboard")
    T0 = surface_pose(plant.surface, 0.0, 0.0, 0.12)
    q0 = start_at(robot, plant, T0)
    ctrl = WholeBodyController(robot, _only(task.controller, "frame"))
    ctrl.reset(q0)
    target = _offset_target(T0)
    for _ in range(2000):
        tau, st = ctrl.update(plant.q, plant.dq, plant.measured_torque(), Reference(pose=target))
        assert not st.fallback
        plant.step(tau)
    Tp = plant.tool_pose()
    assert np.linalg.norm(Tp[:3, 3] - target[:3, 3]) < 0.5e-3
    assert np.degrees(np.linalg.norm(pin.log3(Tp[:3, :3] @ target[:3, :3].T))) < 0.2


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_normal_alignment_task_alone_converges(robot_name):
    robot, task, plant = make_plant(robot_name, "whiteboard")
    T0 = surface_pose(plant.surface, 0.0, 0.0, 0.12)
    T_tilted = _offset_target(T0)
    q0 = start_at(robot, plant, T_tilted)  # starts 20 deg off the normal
    ctrl = WholeBodyController(robot, _only(task.controller, "normal_alignment"))
    ctrl.reset(q0)
    n = plant.surface.normal(0.0, 0.0)
    cf = ContactFrame(point=plant.surface.point(0.0, 0.0), normal=n, active=True)
    err0 = np.degrees(np.arccos(-plant.tool_pose()[:3, 2] @ n))
    for _ in range(2000):
        tau, st = ctrl.update(plant.q, plant.dq, plant.measured_torque(), Reference(pose=T0), cf)
        assert not st.fallback
        plant.step(tau)
    assert err0 > 19.0
    assert np.degrees(np.arccos(np.clip(-plant.tool_pose()[:3, 2] @ n, -1, 1))) < 0.2


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_posture_task_alone_converges(robot_name):
    robot, task, plant = make_plant(robot_name, "whiteboard")
    T0 = surface_pose(plant.surface, 0.0, 0.0, 0.12)
    q0 = start_at(robot, plant, T0)
    cfg = _only(task.controller, "posture")
    cfg.posture.weight, cfg.posture.kp = 1.0, 100.0
    ctrl = WholeBodyController(robot, cfg)
    ctrl.reset(q0)
    q_ref = q0 + np.deg2rad(20.0) * np.where(np.arange(robot.n) % 2 == 0, 1.0, -1.0)
    q_ref = np.clip(q_ref, robot.q_min + 0.1, robot.q_max - 0.1)
    ctrl.posture_task.q_ref = q_ref
    for _ in range(2000):
        tau, st = ctrl.update(plant.q, plant.dq, plant.measured_torque(), Reference(pose=T0))
        assert not st.fallback
        plant.step(tau)
    assert np.degrees(np.max(np.abs(plant.q - q_ref))) < 0.2


def _gains(cfg):
    cfg.normal_alignment.kp = 2500.0
    cfg.frame.kp_orientation = 2500.0


@pytest.mark.parametrize("robot_name", ROBOTS)
@pytest.mark.parametrize("task_name", ("whiteboard", "windscreen"))
def test_press_while_sliding(robot_name, task_name):
    """10 N reference while sliding 20 cm at 0.1 m/s: mean force error < 0.5 N once sliding (after
    the first 0.5 s), < 3.5 N over the breakaway before it (the iiwa14's squeegee: 2.7 N without
    the friction feed-forward, 3.0 N with it; the others below 1.1 N), alignment < 1 deg."""
    f_gt, f_est, align, fallbacks = press_and_slide(robot_name, task_name, config_edit=_gains)
    assert fallbacks == 0
    assert len(f_gt) == 2000
    assert np.all(f_gt[::10] >= 0.0)
    assert np.mean(window_mean(f_gt) > 2.0) > 0.99  # stayed in contact
    err = np.abs(window_mean(f_gt) - 10.0)
    assert np.mean(err[50:]) < 0.5
    assert np.mean(err[:50]) < 3.5
    assert abs(np.mean(f_gt) - 10.0) < 1.0
    assert np.degrees(np.max(align)) < 1.0


@pytest.mark.parametrize("robot_name", ROBOTS)
@pytest.mark.parametrize("task_name", ("whiteboard", "windscreen"))
def test_momentum_observer_tracks_ground_truth(robot_name, task_name):
    """5 % link-mass mismatch and 0.1 N m torque noise: RMS normal-force estimate error < 1 N."""
    f_gt, f_est, _, _ = press_and_slide(robot_name, task_name, config_edit=_gains,
                                        mismatch=PlantMismatch(mass_scale=1.05), noise=0.1, seed=3)
    rms = np.sqrt(np.mean((window_mean(f_est) - window_mean(f_gt)) ** 2))
    assert rms < 1.0
    assert np.mean(window_mean(f_gt)) > 5.0  # a real contact force was estimated


def test_observer_without_tare_is_biased_by_mass_mismatch():
    """The tare is what removes the model error: without it the estimate is off by more."""
    def no_tare(cfg):
        _gains(cfg)
        cfg.estimator.tare_on_contact = False

    f_gt, f_est, _, _ = press_and_slide("iiwa14", "whiteboard", config_edit=no_tare,
                                        mismatch=PlantMismatch(mass_scale=1.05), length=0.05)
    rms = np.sqrt(np.mean((window_mean(f_est) - window_mean(f_gt)) ** 2))
    assert rms > 1.0


def test_contact_frame_switched_back_on_while_pressing_keeps_the_tare():
    """The contact frame drops out for 30 ms mid-slide while the tool still presses at 10 N: the
    observer is not re-tared then (it would take the 10 N as model error and read ~0 N)."""
    t_blink = 0.3 + 1.0 + 0.5
    f_gt, f_est, _, fallbacks = press_and_slide("iiwa14", "whiteboard", config_edit=_gains,
                                                mismatch=PlantMismatch(mass_scale=1.05), length=0.1,
                                                blink=(t_blink, t_blink + 0.03))
    after = slice(int(0.6 / 1e-3), None)  # from 0.1 s after the blink to the end of the slide
    assert fallbacks == 0
    assert np.mean(window_mean(f_gt[after])) > 5.0
    assert np.sqrt(np.mean((window_mean(f_est[after]) - window_mean(f_gt[after])) ** 2)) < 1.0


@pytest.mark.parametrize("bounded", (True, False))
def test_a_reference_that_jumps_is_chased_at_the_bounded_speed(bounded):
    """The reference turns 1 rad about the tool axis and moves 10 cm in one tick. With the frame
    task's speed bound (2 rad/s, 1 m/s) the tool follows at those speeds and no joint reaches its
    velocity limit; without it the wrist runs into the limit. Both end at the target."""
    robot, task, plant = make_plant("iiwa14", "whiteboard")
    cfg = _only(task.controller, "frame")
    cfg.frame.kp_orientation = 2500.0
    if not bounded:
        cfg.frame.max_linear_speed = cfg.frame.max_angular_speed = None
    T0 = surface_pose(plant.surface, 0.0, 0.0, 0.12)
    q0 = start_at(robot, plant, T0)
    ctrl = WholeBodyController(robot, cfg)
    ctrl.reset(q0)
    target = T0.copy()
    target[:3, :3] = pin.exp3(np.array([0.0, 0.0, 1.0])) @ T0[:3, :3]
    target[:3, 3] += [0.0, 0.10, 0.0]
    w_peak = v_peak = dq_ratio = 0.0
    for _ in range(2500):
        tau, st = ctrl.update(plant.q, plant.dq, plant.measured_torque(), Reference(pose=target))
        assert not st.fallback
        plant.step(tau)
        ctrl.state.update(plant.q, plant.dq)
        w_peak = max(w_peak, float(np.linalg.norm(ctrl.state.twist[3:])))
        v_peak = max(v_peak, float(np.linalg.norm(ctrl.state.twist[:3])))
        dq_ratio = max(dq_ratio, float(np.max(np.abs(plant.dq) / robot.v_max)))
    Tp = plant.tool_pose()
    assert np.linalg.norm(Tp[:3, 3] - target[:3, 3]) < 1e-3
    assert np.degrees(np.linalg.norm(pin.log3(Tp[:3, :3] @ target[:3, :3].T))) < 0.5
    if bounded:
        assert w_peak < 2.0 * 1.1 and v_peak < 1.0 * 1.1, (w_peak, v_peak)
        assert dq_ratio < 0.9, dq_ratio
    else:
        assert dq_ratio > 0.9, dq_ratio
