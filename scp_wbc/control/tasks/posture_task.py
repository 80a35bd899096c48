"""Joint posture (null-space) task."""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dposv

from scp_wbc.control.config import critically_damped
from scp_wbc.control.state import RobotState
from scp_wbc.control.tasks.task import Task


class PostureTask(Task):
    """Pull the joints to ``q_ref``: error ``q - q_ref`` (rad), Jacobian I, objective
    ``|| sqrt(w) N (qdd - (-Kp (q - q_ref) - Kd dq)) ||^2``.

    With ``nullspace`` on, ``N = I - J^T (J J^T + mu I)^-1 J`` projects onto the null space of the
    tool Jacobian J, so the posture never trades off tool accuracy; otherwise N = I (then use a
    low weight)."""

    name = "posture"

    def __init__(self, q_ref: np.ndarray, weight: float = 1e-3, kp: float = 25.0, kd: float | None = None,
                 nullspace: bool = True, mu: float = 1e-6) -> None:
        self.q_ref = np.asarray(q_ref, float).copy()
        self.nullspace, self.mu = nullspace, mu
        self.set_gains(weight, kp, kd)

    def set_gains(self, weight: float, kp: float, kd: float | None = None) -> None:
        self.weight, self.kp, self.kd = weight, kp, critically_damped(kp, kd)

    def compute_error(self, state: RobotState) -> np.ndarray:
        return state.q - self.q_ref

    def compute_jacobian(self, state: RobotState) -> np.ndarray:
        return np.eye(state.n)

    def _projector(self, state: RobotState) -> np.ndarray:
        J = state.J
        JJt = J @ J.T
        JJt.flat[:: JJt.shape[0] + 1] += self.mu
        return state.eye - J.T @ dposv(JJt, J)[1]

    def compute_normal_equations(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """``(w N N, w N N target)`` (N is symmetric)."""
        target = -self.kp * (state.q - self.q_ref) - self.kd * state.dq
        if not self.nullspace:
            return self.weight * state.eye, self.weight * target
        N = self._projector(state)
        wNN = self.weight * (N @ N)
        return wNN, wNN @ target

    def compute_qp_objective(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        s = np.sqrt(self.weight)
        target = -self.kp * (state.q - self.q_ref) - self.kd * state.dq
        if not self.nullspace:
            return s * state.eye, s * target
        N = self._projector(state)
        return s * N, s * (N @ target)
