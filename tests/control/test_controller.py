"""WholeBodyController: fault handling, configuration, impedance mode, status."""

import numpy as np
import pytest

from control_pin_plant import PinPlant
from scp_wbc.config import ConfigError, from_dict
from scp_wbc.control import ContactFrame, ControllerConfig, Reference, WholeBodyController
from scp_wbc.control.qp import QPResult


def _controller(robot, **kw):
    ctrl = WholeBodyController(robot, ControllerConfig(**kw))
    ctrl.reset(robot.q_home)
    return ctrl


def _within_limits(robot, tau):
    return bool(np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= robot.tau_max))


def test_nan_reference_falls_back(robot):
    ctrl = _controller(robot)
    T = robot.frame_pose(robot.q_home)
    T[0, 3] = np.nan
    dq = np.full(robot.n, 0.2)
    tau, st = ctrl.update(robot.q_home, dq, None, Reference(pose=T))
    assert st.fallback and "reference" in st.fallback_reason
    assert _within_limits(robot, tau)
    expected = robot.gravity(robot.q_home) + robot.damping * dq - ctrl.config.fallback_damping * dq
    assert np.allclose(tau, np.clip(expected, -robot.tau_max, robot.tau_max))
    tau, st = ctrl.update(robot.q_home, dq, None, Reference(pose=robot.frame_pose(robot.q_home),
                                                            twist=np.full(6, np.inf)))
    assert st.fallback and _within_limits(robot, tau)
    cf = ContactFrame(point=np.zeros(3), normal=np.zeros(3))
    tau, st = ctrl.update(robot.q_home, dq, None, Reference(pose=robot.frame_pose(robot.q_home)), cf)
    assert st.fallback and _within_limits(robot, tau)


def test_nan_state_falls_back(robot):
    ctrl = _controller(robot)
    q = robot.q_home.copy()
    q[2] = np.nan
    tau, st = ctrl.update(q, np.zeros(robot.n), None, Reference(pose=np.eye(4)))
    assert st.fallback and _within_limits(robot, tau)


def test_injected_solver_failure_falls_back(robot):
    ctrl = _controller(robot)
    ref = Reference(pose=robot.frame_pose(robot.q_home))
    ctrl.fail_next_solve = True
    tau, st = ctrl.update(robot.q_home, np.zeros(robot.n), None, ref)
    assert st.fallback and "injected" in st.fallback_reason and _within_limits(robot, tau)
    tau, st = ctrl.update(robot.q_home, np.zeros(robot.n), None, ref)
    assert not st.fallback

    def broken(*args):
        return QPResult(np.full(robot.n, np.nan), True, 1, 0.0, "solved")

    ctrl.qp.solve = broken
    tau, st = ctrl.update(robot.q_home, np.zeros(robot.n), None, ref)
    assert st.fallback and _within_limits(robot, tau)


def test_infeasible_qp_falls_back_within_torque_limits(robot):
    """Joint speeds far above v_max cannot be braked within one tick: the QP is infeasible."""
    ctrl = _controller(robot)
    dq = 3.0 * robot.v_max
    tau, st = ctrl.update(robot.q_home, dq, None, Reference(pose=robot.frame_pose(robot.q_home)))
    assert st.fallback and "qp failed" in st.fallback_reason
    assert _within_limits(robot, tau)


def test_unreachable_reference_stays_finite_and_limited(robot):
    ctrl = _controller(robot)
    plant = PinPlant(robot)
    plant.reset(robot.q_home)
    T = robot.frame_pose(robot.q_home)
    T[:3, 3] = [50.0, -50.0, 50.0]
    for _ in range(500):
        tau, st = ctrl.update(plant.q, plant.dq, plant.applied_torque, Reference(pose=T))
        assert not st.fallback and _within_limits(robot, tau)
        plant.step(tau)
    assert st.active_limits  # something binds while chasing an unreachable target


def test_status_reports_errors_and_stage_times(robot):
    ctrl = _controller(robot)
    T = robot.frame_pose(robot.q_home)
    T[0, 3] += 0.01
    _, st = ctrl.update(robot.q_home, np.zeros(robot.n), np.zeros(robot.n), Reference(pose=T))
    assert st.task_errors["position"] == pytest.approx(0.01)
    assert {"model", "estimator", "tasks", "limits", "qp"} <= set(st.stage_times)
    assert st.iterations >= 0 and st.solve_time > 0.0 and st.qdd is not None


def test_force_task_adds_normal_push(robot):
    """In contact, the torque carries -J^T n f_cmd on top of the QP's M qdd + h."""
    ctrl = _controller(robot)
    T = robot.frame_pose(robot.q_home)
    n = -T[:3, 2]
    cf = ContactFrame(point=T[:3, 3], normal=n, active=True)
    tau, st = ctrl.update(robot.q_home, np.zeros(robot.n), None, Reference(pose=T, force_normal=7.0), cf)
    assert st.force_command == pytest.approx(7.0)  # feed-forward before the first touch
    s = ctrl.state
    tau_qp = s.M @ st.qdd + s.h
    J = s.J[:3]
    assert np.allclose(tau - tau_qp, -J.T @ n * 7.0, atol=1e-6)


def test_configure_hot_reload_and_yaml():
    data = {"mode": "qp", "backend": "daqp", "frame": {"kp_position": 100.0, "weight_normal": 2.0},
            "force": {"force_ref": 12.0}, "limits": {"position_margin": 0.1}}
    cfg = from_dict(ControllerConfig, data, "task.yaml")
    assert cfg.frame.kp_position == 100.0 and cfg.force.force_ref == 12.0
    with pytest.raises(ConfigError, match="controller.frame.kp_positon|kp_positon"):
        from_dict(ControllerConfig, {"frame": {"kp_positon": 1.0}}, "task.yaml")
    with pytest.raises(ConfigError, match="position_margin"):
        from_dict(ControllerConfig, {"limits": {"position_margin": -1.0}}, "task.yaml")
    with pytest.raises(ConfigError, match="mode"):
        from_dict(ControllerConfig, {"mode": "admittance"}, "task.yaml")
    from scp_wbc.robot import load_robot

    robot = load_robot("iiwa14")
    ctrl = WholeBodyController(robot, cfg)
    assert ctrl.backend == "daqp"
    assert ctrl.frame_task.kd[0] == pytest.approx(20.0)  # critically damped default
    cfg2 = from_dict(ControllerConfig, {"frame": {"kp_position": 400.0, "kd_position": 10.0}}, "b.yaml")
    ctrl.configure(cfg2)
    assert ctrl.backend == "proxsuite" and ctrl.frame_task.kd[0] == 10.0


def test_backend_argument_overrides_config(robot):
    ctrl = WholeBodyController(robot, ControllerConfig(), backend="quadprog")
    tau, st = ctrl.update(robot.q_home, np.zeros(robot.n), None, Reference(pose=robot.frame_pose(robot.q_home)))
    assert ctrl.backend == "quadprog" and not st.fallback


def test_impedance_mode_holds_and_respects_torque_limits(robot):
    cfg = ControllerConfig(mode="impedance")
    ctrl = WholeBodyController(robot, cfg)
    plant = PinPlant(robot)
    plant.reset(robot.q_home)
    T0 = robot.frame_pose(robot.q_home)
    target = T0.copy()
    target[:3, 3] += [0.03, 0.0, -0.02]
    stiff = np.array([1500.0, 1500.0, 1500.0, 80.0, 80.0, 80.0])
    for _ in range(2000):
        tau, st = ctrl.update(plant.q, plant.dq, plant.applied_torque, Reference(pose=target, stiffness=stiff))
        assert _within_limits(robot, tau) and not st.fallback
        plant.step(tau)
    assert np.linalg.norm(robot.frame_pose(plant.q)[:3, 3] - target[:3, 3]) < 1e-3
    # a virtual target 10 m away saturates the torques but never exceeds them
    far = T0.copy()
    far[:3, 3] += [10.0, 0.0, 0.0]
    tau, st = ctrl.update(plant.q, plant.dq, None, Reference(pose=far, stiffness=stiff * 10))
    assert _within_limits(robot, tau) and st.active_limits
    ctrl.set_mode("qp")
    assert ctrl.config.mode == "qp"


@pytest.mark.parametrize("enforce", [True, False])
def test_impedance_matches_law_when_no_limit_binds(robot, enforce):
    cfg = ControllerConfig(mode="impedance")
    cfg.impedance.enforce_limits = enforce
    ctrl = WholeBodyController(robot, cfg)
    T = robot.frame_pose(robot.q_home)
    T[:3, 3] += [0.01, 0.0, 0.0]
    stiff = np.array([500.0, 500.0, 500.0, 30.0, 30.0, 30.0])
    dq = np.full(robot.n, 0.05)
    tau, st = ctrl.update(robot.q_home, dq, None, Reference(pose=T, stiffness=stiff))
    s = ctrl.state
    law = ctrl.impedance.compute(s, T, stiff) + robot.damping * dq
    assert not st.fallback and np.allclose(tau, law, atol=1e-6)


def test_impedance_with_limit_filter_keeps_joints_inside(robot):
    """A stiff virtual target far away for 3 s: the limit QP keeps q and dq inside their limits."""
    ctrl = WholeBodyController(robot, ControllerConfig(mode="impedance"))
    plant = PinPlant(robot)
    plant.reset(robot.q_home)
    far = robot.frame_pose(robot.q_home)
    far[:3, 3] = [-1.0, 1.5, 2.0]
    stiff = np.array([3000.0, 3000.0, 3000.0, 200.0, 200.0, 200.0])
    worst_q, worst_dq = -np.inf, 0.0
    for _ in range(3000):
        tau, st = ctrl.update(plant.q, plant.dq, plant.applied_torque, Reference(pose=far, stiffness=stiff))
        assert _within_limits(robot, tau) and not st.fallback
        plant.step(tau)
        worst_q = max(worst_q, float(np.max(np.maximum(plant.q - robot.q_max, robot.q_min - plant.q))))
        worst_dq = max(worst_dq, float(np.max(np.abs(plant.dq) / robot.v_max)))
    assert worst_q <= 0.0 and worst_dq <= 1.0


def _wrench_of(state, tau):
    """The task-space wrench (6,) [N; N m] a torque applies at the tool: ``Jbar^T (tau - h)``
    (the null-space torque does not show through ``Jbar^T``)."""
    Minv_JT = np.linalg.solve(state.M, state.J.T)
    Lambda = np.linalg.inv(state.J @ Minv_JT + 1e-6 * np.eye(6))
    return (Minv_JT @ Lambda).T @ (tau - state.h)


def test_impedance_stiffness_along_a_tilted_tool_acts_as_a_rotated_matrix(robot):
    """A stiffness frame tilted 30 degrees about world x (a tilted tool's), soft along its z
    (400 N/m) and stiff across (1500 N/m): a 1 cm error along that z pulls 4 N along it and
    nothing across. The world
    diagonal of ``R K R^T`` alone (revisions 1 and 2, ``impedance.rotate_stiffness`` off) pulls
    8.1 N along it and 2.4 N across."""
    from scp_wbc import quaternion as qt
    from scp_wbc.control.state import RobotState

    state = RobotState(robot)
    state.update(robot.q_home, np.zeros(robot.n))
    R = qt.quat_to_matrix(qt.quat_from_rotvec(np.array([np.pi / 6, 0.0, 0.0])))
    z = R[:, 2]
    target = np.eye(4)
    target[:3, :3] = state.R
    target[:3, 3] = state.p + 0.01 * z
    K = np.array([1500.0, 1500.0, 400.0, 60.0, 60.0, 60.0])
    ctrl = WholeBodyController(robot, ControllerConfig(mode="impedance"))
    F = _wrench_of(state, ctrl.impedance.compute(state, target, K, frame=R))
    np.testing.assert_allclose(F[:3], 4.0 * z, atol=1e-3)
    np.testing.assert_allclose(F[3:], 0.0, atol=1e-3)
    diagonal = 1500.0 + (400.0 - 1500.0) * z ** 2  # diag(R K R^T), translation block
    cfg = ControllerConfig(mode="impedance")
    for rotate, want in ((True, 4.0 * z), (False, diagonal * 0.01 * z)):
        cfg.impedance.rotate_stiffness = rotate
        c = WholeBodyController(robot, cfg)  # the limit filter included: nothing binds at rest
        ref = Reference(pose=target, stiffness=K, stiffness_frame=R)
        tau, st = c.update(robot.q_home, np.zeros(robot.n), None, ref)
        assert not st.fallback
        np.testing.assert_allclose(_wrench_of(c.state, tau)[:3], want, atol=2e-3)
    assert float(want @ z) == pytest.approx(8.125) and np.linalg.norm(want - (want @ z) * z) > 2.3


def test_impedance_reports_its_wrench_split_into_spring_and_damping(robot):
    """The law's ``spring`` and ``damping`` (along the stiffness frame's axes) add up to the
    wrench its torque applies; a tool moving 0.1 m/s along the frame's z towards a reference that
    moves 0.2 m/s the same way is damped forwards (pushed along +z), at rest it is damped back."""
    from scp_wbc import quaternion as qt
    from scp_wbc.control.state import RobotState

    R = qt.quat_to_matrix(qt.quat_from_rotvec(np.array([np.pi / 6, 0.0, 0.0])))
    z = R[:, 2]
    K = np.array([1500.0, 1500.0, 400.0, 60.0, 60.0, 60.0])
    ctrl = WholeBodyController(robot, ControllerConfig(mode="impedance"))
    state = RobotState(robot)
    state.update(robot.q_home, np.zeros(robot.n))
    dq = np.linalg.pinv(state.J) @ np.concatenate([0.1 * z, np.zeros(3)])
    state.update(robot.q_home, dq)
    target = np.eye(4)
    target[:3, :3] = state.R
    target[:3, 3] = state.p + 0.01 * z
    for ref_speed, sign in ((0.2, 1.0), (0.0, -1.0)):
        twist = np.concatenate([ref_speed * z, np.zeros(3)])
        tau = ctrl.impedance.compute(state, target, K, twist, frame=R)
        law = ctrl.impedance
        np.testing.assert_allclose(law.spring[:3], [0.0, 0.0, 4.0], atol=1e-6)
        assert sign * law.damping[2] > 1.0 and np.abs(law.damping[:2]).max() < 1e-3 * abs(law.damping[2])
        np.testing.assert_allclose(_wrench_of(state, tau), np.kron(np.eye(2), R) @ (law.spring + law.damping),
                                   atol=1e-3)
