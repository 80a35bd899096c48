"""The robot file's working range: the controller and the IK keep a joint inside it (the iiwa's
elbow short of its stretched singularity), the plant's limits stay the URDF's, and a bad range is
refused with the file and key."""

import numpy as np
import pytest

from scp_wbc.config import ConfigError
from scp_wbc.control import ControllerConfig, Reference, WholeBodyController
from scp_wbc.paths import resolve_robot_file
from scp_wbc.robot import load_robot
from scp_wbc.robot.ik import solve_pose_ik

from conftest import _tool_offset
from control_pin_plant import PinPlant


def _iiwa(narrow: bool):
    r = load_robot("iiwa14")
    r.set_tool(_tool_offset(), mass=0.3, com=(0.0, 0.0, 0.03), inertia_diag=(1e-4, 1e-4, 1e-4))
    if not narrow:
        r.working_lower = r.working_upper = None
    return r


def test_iiwa_elbow_range_is_narrowed_and_the_hardware_limits_are_not():
    r = load_robot("iiwa14")
    assert r.work_max[3] == pytest.approx(-0.25)
    assert r.work_min[3] == pytest.approx(r.q_min[3])  # clipped to the URDF's -2.0944
    assert r.q_max[3] == pytest.approx(2.0944, abs=1e-4)  # the plant and the safety monitor keep these
    others = [j for j in range(r.n) if j != 3]
    assert np.array_equal(r.work_min[others], r.q_min[others]) and np.array_equal(r.work_max[others], r.q_max[others])
    p = load_robot("panda")
    assert np.array_equal(p.work_max, p.q_max)  # no range given: the position limits


def _reach(r, cfg: ControllerConfig) -> tuple[np.ndarray, int, float]:
    """Joint 4 (rad) over 2.5 s of reaching 0.67 m past the home pose, the fallback count and
    the final tool error (m)."""
    ctrl = WholeBodyController(r, cfg)
    plant = PinPlant(r)
    plant.reset(r.q_home)
    ctrl.reset(r.q_home)
    target = r.frame_pose(r.q_home)
    target[:3, 3] += np.array([0.6, 0.0, 0.3])
    q4, fallback = [], 0
    for _ in range(2500):
        tau, st = ctrl.update(plant.q, plant.dq, None, Reference(pose=target), None)
        fallback += st.fallback
        plant.step(tau)
        q4.append(plant.q[3])
    return np.array(q4), fallback, float(np.linalg.norm(ctrl.state.p - target[:3, 3]))


def test_reaching_past_the_workspace_keeps_the_elbow_bent():
    """A target 0.67 m beyond the home pose: without the range the elbow stretches through 0 rad
    and folds the other way; with it joint 4 stops at the range less the position margin."""
    cfg = ControllerConfig()
    out = {}
    for narrow in (True, False):
        q4, fallback, err = _reach(_iiwa(narrow), cfg)
        out[narrow] = (float(q4.max()), fallback, err)
    assert out[False][0] > 0.0  # through the stretched singularity
    assert out[True][0] <= -0.25 - cfg.limits.position_margin + 2e-3
    assert out[True][1] == 0 and out[False][1] == 0
    assert out[True][2] < out[False][2] + 0.03  # the tool still reaches almost as far


def test_controller_option_working_range_off_drops_the_range_from_the_position_limit():
    """``limits.working_range: false`` (how the committed free-form and windscreen datasets were
    recorded): the controller runs on the URDF's position limits, exactly as for a robot file
    without the range, and the elbow stretches through 0 rad."""
    from scp_wbc.config import from_dict

    cfg = from_dict(ControllerConfig, {"limits": {"working_range": False}}, "test")
    q4_off, _, _ = _reach(_iiwa(narrow=True), cfg)
    q4_bare, _, _ = _reach(_iiwa(narrow=False), ControllerConfig())
    assert np.array_equal(q4_off, q4_bare)
    assert q4_off.max() > 0.0


def test_ik_keeps_the_working_range():
    """A target that the stretched arm reaches: the IK inside the range gets as close as it can
    with joint 4 <= -0.25 rad and reports failure; a target inside the range is solved."""
    r = _iiwa(True)
    q_far = r.q_home.copy()
    q_far[3] = -0.05
    far = solve_pose_ik(r, r.frame_pose(q_far), restarts=3)
    assert far.q[3] <= -0.25 + 1e-6
    assert not far.success and far.pos_err > 1e-3
    q_near = r.q_home.copy()
    q_near[3] = -0.6
    near = solve_pose_ik(r, r.frame_pose(q_near), restarts=3)
    assert near.success and near.q[3] <= -0.25 + 1e-6
    assert r.within_limits(near.q, working=True)


@pytest.mark.parametrize("block, message", [
    ("working_range: {joint_9: [-1.0, 1.0]}", "not an arm joint"),
    ("working_range: {joint_4: [0.5, -0.5]}", "lower < upper"),
    ("working_range: {joint_4: [2.5, 3.0]}", "does not overlap"),
    ("working_range: {joint_4: [-1.0]}", "expected a list of 2"),
    ("working_range: {joint_4: [-2.0, -1.6]}", "outside 'limits.working_range'"),  # q_home[3] = -1.4
])
def test_a_bad_working_range_names_the_file_and_key(tmp_path, block, message):
    yaml_path = resolve_robot_file("iiwa14")
    text = yaml_path.read_text().split("\nlimits:")[0]
    text = text.replace("urdf: iiwa14/iiwa14.urdf", f"urdf: {yaml_path.parent / 'iiwa14' / 'iiwa14.urdf'}")
    path = tmp_path / "arm.yaml"
    path.write_text(text + "\nlimits:\n  " + block + "\n")
    with pytest.raises(ConfigError, match=message) as exc:
        load_robot(path)
    assert "arm.yaml" in str(exc.value) and "working_range" in str(exc.value)
