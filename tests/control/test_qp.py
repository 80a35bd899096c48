"""Dense QP: proxsuite (warm-started, kept alive) against the qpsolvers backends."""

import numpy as np
import pinocchio as pin
import pytest

from control_pin_plant import PinPlant
from scp_wbc.control import ControllerConfig, Reference, WholeBodyController
from scp_wbc.control.qp import DenseQP, QPBackendError


def _logged_problems(robot, ticks=1000):
    """Run the controller on a moving target and log every QP it solved (with its solution)."""
    plant = PinPlant(robot)
    plant.reset(robot.q_home)
    controller = WholeBodyController(robot, ControllerConfig())
    log = []
    solve = controller.qp.solve

    def spy(*args):
        res = solve(*args)
        log.append((tuple(np.array(a, copy=True) for a in args), res.x))
        return res

    controller.qp.solve = spy
    T0 = robot.frame_pose(robot.q_home)
    for k in range(ticks):
        t = k * plant.dt
        ref = T0.copy()
        ref[:3, 3] += [0.3 * np.sin(2.0 * t), 0.4 * np.sin(3.0 * t), 0.3 * np.sin(1.5 * t)]  # large: limits bind
        ref[:3, :3] = T0[:3, :3] @ pin.exp3(np.array([0.4 * np.sin(t), 0.0, 0.3]))
        tau, status = controller.update(plant.q, plant.dq, plant.applied_torque, Reference(pose=ref), None)
        assert not status.fallback
        plant.step(tau)
    return log


@pytest.mark.filterwarnings("ignore::PendingDeprecationWarning")
def test_backends_agree_on_logged_ticks(robot):
    log = _logged_problems(robot, 1000)
    assert len(log) == 1000
    daqp = DenseQP(robot.n, robot.n, "daqp")
    worst = 0.0
    for args, x_prox in log:
        res = daqp.solve(*args)
        assert res.success
        worst = max(worst, float(np.max(np.abs(res.x - x_prox)) / max(1.0, np.max(np.abs(x_prox)))))
    assert worst < 1e-4
    for backend in ("quadprog", "osqp"):
        qp = DenseQP(robot.n, robot.n, backend)
        for args, x_prox in log[::100]:
            res = qp.solve(*args)
            assert res.success
            assert np.max(np.abs(res.x - x_prox)) / max(1.0, np.max(np.abs(x_prox))) < 1e-4, backend


def test_some_logged_ticks_have_active_constraints(robot):
    """The agreement test above is only meaningful if constraints bind in some ticks."""
    log = _logged_problems(robot, 300)
    active = 0
    for (H, g, C, l, u, lb, ub), x in log:
        tau_rows = C @ x
        active += bool(np.any(x >= ub - 1e-6) or np.any(x <= lb + 1e-6)
                       or np.any(tau_rows >= u - 1e-6) or np.any(tau_rows <= l + 1e-6))
    assert active > 0


def test_proxsuite_object_is_reused_and_warm_started():
    import proxsuite

    qp = DenseQP(2, 2)
    H, g = np.eye(2), np.array([-1.0, -1.0])
    C, l, u = np.eye(2), -np.ones(2), np.ones(2)
    lb, ub = -10 * np.ones(2), 10 * np.ones(2)
    r1 = qp.solve(H, g, C, l, u, lb, ub)
    obj = qp._qp
    assert obj.settings.initial_guess == proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
    r2 = qp.solve(H, g + 1e-9, C, l, u, lb, ub)
    assert qp._qp is obj
    assert np.allclose(r1.x, [1.0, 1.0]) and np.allclose(r2.x, [1.0, 1.0])
    u2 = np.array([0.5, 2.0])
    r3 = qp.solve(H, g, C, l, u2, lb, ub)
    assert np.allclose(r3.x, [0.5, 1.0], atol=1e-7)


def test_unknown_backend():
    with pytest.raises(QPBackendError):
        DenseQP(2, 2, "cplex")


def test_infeasible_problem_fails_cleanly():
    for backend in ("proxsuite", "daqp"):
        qp = DenseQP(1, 1, backend)
        res = qp.solve(np.eye(1), np.zeros(1), np.eye(1), np.array([2.0]), np.array([3.0]),
                       np.array([-1.0]), np.array([1.0]))
        assert not res.success and res.x is None
