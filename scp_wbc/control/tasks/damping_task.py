"""Joint damping / acceleration regularisation."""

from __future__ import annotations

import numpy as np

from scp_wbc.control.state import RobotState
from scp_wbc.control.tasks.task import Task


class DampingTask(Task):
    """Regularise ``qdd`` towards ``-kd dq``: error ``dq`` (rad/s), Jacobian of the damped quantity
    w.r.t. the velocity is I; objective ``|| sqrt(w) (qdd + kd dq) ||^2``. Keeps the QP strictly
    convex and damps motion the other tasks leave free."""

    name = "damping"

    def __init__(self, weight: float = 1e-5, kd: float = 5.0) -> None:
        self.weight, self.kd = weight, kd

    def compute_error(self, state: RobotState) -> np.ndarray:
        return state.dq

    def compute_jacobian(self, state: RobotState) -> np.ndarray:
        return np.eye(state.n)

    def compute_normal_equations(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        return self.weight * state.eye, -(self.weight * self.kd) * state.dq

    def compute_qp_objective(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        s = np.sqrt(self.weight)
        return s * state.eye, -s * self.kd * state.dq
