"""SingularityDampingTask: nothing away from singularities, damping along the singular directions
near one, and what that buys the controller there."""

import numpy as np
import pytest

from scp_wbc.config import ConfigError, from_dict
from scp_wbc.control import ControllerConfig, Reference, RobotState, WholeBodyController
from scp_wbc.control.tasks import SingularityDampingTask
from scp_wbc.robot import load_robot


def _near_singular_iiwa(eps: float = 0.05):
    """The iiwa14 at home with the shoulder (q2) and the wrist (q6) both ``eps`` rad from zero:
    joints 1 / 3 and 5 / 7 nearly coaxial, one singular value of the tool Jacobian ~ eps."""
    robot = load_robot("iiwa14")
    q = robot.q_home.copy()
    q[1] = q[5] = eps
    return robot, q


def test_no_rows_away_from_singularities(robot):
    state = RobotState(robot)
    state.update(robot.q_home, np.full(robot.n, 0.1))
    task = SingularityDampingTask(threshold=0.1, weight=0.01)
    assert task.compute_normal_equations(state) is None
    assert task.sigma_min > 0.1
    A, b = task.compute_qp_objective(state)
    assert A.shape == (0, robot.n) and b.shape == (0,)


def test_controller_is_unchanged_away_from_singularities(robot):
    """Above the threshold the task must not change a single bit of the torque."""
    q, dq = robot.q_home, np.linspace(-0.2, 0.2, robot.n)
    T = robot.frame_pose(q)
    T[:3, 3] += [0.01, -0.02, 0.01]
    out = []
    for on in (False, True):
        cfg = ControllerConfig()
        cfg.singularity.active = on
        ctrl = WholeBodyController(robot, cfg)
        ctrl.reset(q)
        out.append(ctrl.update(q, dq, None, Reference(pose=T)))
    assert np.array_equal(out[0][0], out[1][0])
    assert np.isnan(out[0][1].sigma_min) and out[1][1].sigma_min > 0.1


def test_damps_exactly_the_singular_directions():
    robot, q = _near_singular_iiwa(0.05)
    state = RobotState(robot)
    dq = np.linspace(-0.3, 0.3, robot.n)
    state.update(q, dq)
    task = SingularityDampingTask(threshold=0.1, weight=0.01, kd=2.0)
    AtA, Atb = task.compute_normal_equations(state)
    _, sigma, Vt = np.linalg.svd(state.J)
    assert sigma[-1] < 0.1 and sigma[-2] > 0.1  # one direction is near-singular here
    v = Vt[5]
    w = 0.01 * (1.0 - (sigma[-1] / 0.1) ** 2)
    assert np.isclose(v @ AtA @ v, w)
    for k in (0, 1, 2, 3, 4, 6):  # the well-conditioned directions and J's null space: untouched
        assert np.linalg.norm(AtA @ Vt[k]) < 1e-12
    assert np.allclose(Atb, -2.0 * w * v * (v @ dq))
    assert np.allclose(task.compute_jacobian(state), v[None, :]) or np.allclose(task.compute_jacobian(state), -v[None, :])
    # the closer to the singularity, the heavier the damping
    state.update(_near_singular_iiwa(0.02)[1], dq)
    AtA_closer, _ = task.compute_normal_equations(state)
    assert np.trace(AtA_closer) > np.trace(AtA)


def test_bounds_the_joint_acceleration_a_singular_reference_asks_for():
    """A tool velocity reference along the near-singular direction asks for ~ 1 / sigma joint
    accelerations; with the task on the controller asks for several times less."""
    robot, q = _near_singular_iiwa(0.02)
    state = RobotState(robot)
    state.update(q, np.zeros(robot.n))
    U, sigma, _ = np.linalg.svd(state.J)
    twist = 0.2 * U[:, 5] / np.linalg.norm(U[:, 5])
    T = robot.frame_pose(q)
    qdd = []
    for on in (False, True):
        cfg = ControllerConfig()
        cfg.singularity.active = on
        cfg.limits.velocity = cfg.limits.torque = False  # the bare least-squares answer
        ctrl = WholeBodyController(robot, cfg)
        ctrl.reset(q)
        tau, st = ctrl.update(q, np.zeros(robot.n), None, Reference(pose=T, twist=twist))
        assert not st.fallback
        qdd.append(np.linalg.norm(st.qdd))
    assert sigma[-1] < 0.05
    assert qdd[1] < 0.3 * qdd[0]


def test_singularity_block_is_read_strictly_and_applied():
    cfg = from_dict(ControllerConfig, {"singularity": {"threshold": 0.2, "weight": 0.05}}, "task.yaml")
    robot = load_robot("iiwa14")
    ctrl = WholeBodyController(robot, cfg)
    assert (ctrl.singularity_task.threshold, ctrl.singularity_task.weight) == (0.2, 0.05)
    with pytest.raises(ConfigError, match="treshold"):
        from_dict(ControllerConfig, {"singularity": {"treshold": 0.1}}, "task.yaml")
    with pytest.raises(ConfigError, match="singularity.weight"):
        from_dict(ControllerConfig, {"singularity": {"weight": -1.0}}, "task.yaml")
