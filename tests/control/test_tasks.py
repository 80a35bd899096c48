"""Task Jacobians against finite differences, and the acceleration models behind the QP rows."""

import numpy as np
import pinocchio as pin
import pytest

from scp_wbc.control import RobotState, surface_rotation
from scp_wbc.control.tasks import ContactForceTask, DampingTask, FrameTask, NormalAlignmentTask, PostureTask

EPS = 1e-6


def _configuration(robot, seed):
    rng = np.random.default_rng(seed)
    q = robot.random_configuration(rng, margin=0.3)
    dq = rng.uniform(-1.0, 1.0, robot.n)
    return q, dq


def _make_tasks(robot, state, seed):
    rng = np.random.default_rng(100 + seed)
    T = state.pose()
    T_ref = T.copy()
    T_ref[:3, 3] += rng.uniform(-0.05, 0.05, 3)
    T_ref[:3, :3] = T[:3, :3] @ pin.exp3(rng.uniform(-0.3, 0.3, 3))
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    R_s = surface_rotation(n, T_ref[:3, 0])
    frame_world = FrameTask(frame="world")
    frame_world.set_target(T_ref)
    frame_surface = FrameTask(frame="surface")
    frame_surface.set_target(T_ref)
    frame_surface.set_surface_rotation(R_s)
    align = NormalAlignmentTask()
    align.set_surface_rotation(R_s)
    force = ContactForceTask()
    force.set_contact(T[:3, 3] + 0.01 * n, n)
    return [frame_world, frame_surface, align, force, PostureTask(robot.q_home), DampingTask()]


def _fd_jacobian(task, state, q, dq):
    n = state.n
    J = np.empty((task.compute_error(state).shape[0], n))
    for i in range(n):
        d = np.zeros(n)
        d[i] = EPS
        state.update(pin.integrate(state.model, q, d), dq)
        ep = task.compute_error(state)
        state.update(pin.integrate(state.model, q, -d), dq)
        em = task.compute_error(state)
        J[:, i] = (ep - em) / (2 * EPS)
    state.update(q, dq)
    return J


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_task_jacobians_match_finite_differences(robot, seed):
    state = RobotState(robot)
    q, dq = _configuration(robot, seed)
    state.update(q, dq)
    for task in _make_tasks(robot, state, seed):
        if isinstance(task, DampingTask):
            continue  # its error is dq; checked below against the velocity
        J = task.compute_jacobian(state)
        J_fd = _fd_jacobian(task, state, q, dq)
        assert J.shape == J_fd.shape
        assert np.max(np.abs(J - J_fd)) < 1e-6, (task.name, np.max(np.abs(J - J_fd)))


def test_damping_task_jacobian_is_velocity_derivative(robot):
    state = RobotState(robot)
    q, dq = _configuration(robot, 3)
    state.update(q, dq)
    task = DampingTask()
    J = task.compute_jacobian(state)
    fd = np.empty((robot.n, robot.n))
    for i in range(robot.n):
        d = np.zeros(robot.n)
        d[i] = EPS
        state.update(q, dq + d)
        ep = task.compute_error(state)
        state.update(q, dq - d)
        fd[:, i] = (ep - task.compute_error(state)) / (2 * EPS)
    assert np.max(np.abs(J - fd)) < 1e-6


def _trajectory_error_accel(task, state, q, dq, qdd, h=1e-4):
    """Second time derivative of the task error along q(t) = q + dq t + qdd t^2 / 2 (central FD)."""
    vals = []
    for t in (-h, 0.0, h):
        qt = pin.integrate(state.model, q, dq * t + 0.5 * qdd * t * t)
        state.update(qt, dq + qdd * t)
        vals.append(task.compute_error(state))
    state.update(q, dq)
    return (vals[0] - 2 * vals[1] + vals[2]) / h**2


@pytest.mark.parametrize("seed", [0, 1])
def test_normal_alignment_drift_is_exact(robot, seed):
    """The QP rows A qdd - b of the alignment task equal sqrt(w)(e_ddot - e_ddot_des)."""
    state = RobotState(robot)
    q, dq = _configuration(robot, seed)
    qdd = np.random.default_rng(seed).uniform(-2, 2, robot.n)
    state.update(q, dq)
    task = _make_tasks(robot, state, seed)[2]
    A, b = task.compute_qp_objective(state)
    e = task.compute_error(state)
    de = task.compute_jacobian(state) @ dq
    desired = -task.kp * e - task.kd * de
    edd_model = A @ qdd / np.sqrt(task.weight) - (b / np.sqrt(task.weight) - desired)
    edd_fd = _trajectory_error_accel(task, state, q, dq, qdd)
    assert np.max(np.abs(edd_model - edd_fd)) < 1e-4


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_normal_alignment_rows_model_a_turning_target(robot, seed):
    """With the target frame turning at (w_r, alpha_r), A qdd - b is the FD e_ddot of the error
    measured against the turning frame (gains zero, so the rows hold the acceleration model only)."""
    rng = np.random.default_rng(50 + seed)
    state = RobotState(robot)
    q, dq = _configuration(robot, seed)
    qdd = rng.uniform(-2, 2, robot.n)
    w_r, alpha_r = rng.uniform(-1.5, 1.5, 3), rng.uniform(-3, 3, 3)
    state.update(q, dq)
    R0 = surface_rotation(-state.R[:, 2] + rng.uniform(-0.2, 0.2, 3), state.R[:, 0])
    task = NormalAlignmentTask(weight=2.0, kp=0.0, kd=0.0)
    task.set_surface_rotation(R0)
    task.set_reference_rates(w_r, alpha_r)
    A, b = task.compute_qp_objective(state)
    edd_model = (A @ qdd - b) / np.sqrt(task.weight)
    h = 1e-4
    vals = []
    for t in (-h, 0.0, h):
        task.set_surface_rotation(pin.exp3(w_r * t + 0.5 * alpha_r * t * t) @ R0)
        state.update(pin.integrate(state.model, q, dq * t + 0.5 * qdd * t * t), dq + qdd * t)
        vals.append(task.compute_error(state))
    edd_fd = (vals[0] - 2 * vals[1] + vals[2]) / h**2
    assert np.max(np.abs(edd_model - edd_fd)) < 1e-4
    # the still-target model misses the turning frame's terms
    still = NormalAlignmentTask(weight=2.0, kp=0.0, kd=0.0)
    still.set_surface_rotation(R0)
    state.update(q, dq)
    A0, b0 = still.compute_qp_objective(state)
    assert np.max(np.abs((A0 @ qdd - b0) / np.sqrt(2.0) - edd_fd)) > 1e-2


def test_normal_alignment_damps_the_rate_relative_to_the_reference(robot):
    """A tool aligned with the normal and turning with the reference has nothing to correct; with a
    still target the same tool is braked by kd times its tilt rate."""
    state = RobotState(robot)
    q, dq = _configuration(robot, 4)
    state.update(q, dq)
    w = state.twist[3:]
    task = NormalAlignmentTask(weight=1.0, kp=2500.0)
    task.set_surface_rotation(surface_rotation(-state.R[:, 2], state.R[:, 0]))
    # the joint acceleration that keeps the tool's angular velocity on the reference's (alpha_r = 0)
    qdd = np.linalg.lstsq(state.J[3:], -state.dJdq[3:], rcond=None)[0]
    task.set_reference_rates(w, np.zeros(3))
    A, b = task.compute_qp_objective(state)
    assert np.max(np.abs(A @ qdd - b)) < 1e-9
    task.set_reference_rates()
    A, b = task.compute_qp_objective(state)
    tilt_rate = np.linalg.norm(w - (w @ state.R[:, 2]) * state.R[:, 2])
    # (plus the centripetal term P (w x (w x a)), small beside kd |w|)
    assert np.linalg.norm(A @ qdd - b) == pytest.approx(task.kd * tilt_rate, rel=1e-3)


def test_frame_task_rows_model_tool_acceleration(robot):
    """J qdd + dJ dq (the frame task's acceleration model) equals the FD derivative of the tool twist."""
    state = RobotState(robot)
    q, dq = _configuration(robot, 5)
    qdd = np.random.default_rng(5).uniform(-2, 2, robot.n)
    state.update(q, dq)
    a_model = state.J @ qdd + state.dJdq
    h = 1e-6
    tw = []
    for t in (-h, h):
        state.update(pin.integrate(state.model, q, dq * t + 0.5 * qdd * t * t), dq + qdd * t)
        tw.append(state.twist.copy())
    a_fd = (tw[1] - tw[0]) / (2 * h)
    assert np.max(np.abs(a_model - a_fd)) < 1e-5


def test_frame_task_mask_and_surface_frame(robot):
    state = RobotState(robot)
    q, dq = _configuration(robot, 7)
    state.update(q, dq)
    tasks = _make_tasks(robot, state, 7)
    world, surface = tasks[0], tasks[1]
    R = surface.surface_R
    e_w, e_s = world.compute_error(state), surface.compute_error(state)
    assert np.allclose(e_s[:3], R.T @ e_w[:3]) and np.allclose(e_s[3:], R.T @ e_w[3:])
    surface.set_gains(1.0, 1.0, 0.5, 400.0, None, 400.0, None, [True, True, False, True, True, True])
    A, b = surface.compute_qp_objective(state)
    assert np.all(A[2] == 0.0) and b[2] == 0.0 and np.any(A[0] != 0.0)
    assert surface.kd[0] == pytest.approx(2 * np.sqrt(400.0))


def test_force_task_pi_and_leak():
    task = ContactForceTask(force_ref=10.0, kp=0.5, ki=4.0, leak=1.0, integral_limit=5.0, max_force=30.0)
    f = task.update(force_estimate=10.0, dt=1e-3)
    assert f == pytest.approx(10.0)
    for _ in range(20000):
        f = task.update(force_estimate=8.0, dt=1e-3)
    # leaky integral settles at err/leak = 2, clamped by integral_limit/ki = 1.25
    assert task.integral == pytest.approx(1.25)
    assert f == pytest.approx(10.0 + 0.5 * 2.0 + 4.0 * 1.25)
    task.update(force_estimate=1e6, dt=1e-3)
    assert task.command == 0.0


def test_normal_equations_match_rows(robot):
    state = RobotState(robot)
    q, dq = _configuration(robot, 11)
    state.update(q, dq)
    for task in _make_tasks(robot, state, 11):
        A, b = task.compute_qp_objective(state)
        AtA, Atb = task.compute_normal_equations(state)
        assert np.allclose(AtA, A.T @ A, atol=1e-10) and np.allclose(Atb, A.T @ b, atol=1e-10), task.name
    nonproj = PostureTask(robot.q_home, nullspace=False)
    A, b = nonproj.compute_qp_objective(state)
    AtA, Atb = nonproj.compute_normal_equations(state)
    assert np.allclose(AtA, A.T @ A) and np.allclose(Atb, A.T @ b)
