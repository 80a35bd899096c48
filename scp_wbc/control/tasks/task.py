"""Task base class: an error e(q), its Jacobian de/dq and a least-squares QP objective in qdd."""

from __future__ import annotations

import abc

import numpy as np

from scp_wbc.control.state import RobotState


class Task(abc.ABC):
    """An acceleration-level objective.

    A task contributes weighted least-squares rows ``A qdd ~= b`` to the controller's QP,
    i.e. the cost ``||A qdd - b||^2 = qdd^T (A^T A) qdd - 2 b^T A qdd + const``. Weights are
    already folded into ``A`` and ``b`` (rows scaled by ``sqrt(weight)``).
    """

    name: str = "task"

    @abc.abstractmethod
    def compute_error(self, state: RobotState) -> np.ndarray:
        """Task error e (k,) at the state's configuration."""

    @abc.abstractmethod
    def compute_jacobian(self, state: RobotState) -> np.ndarray:
        """Exact Jacobian de/dq (k, n) of :meth:`compute_error`."""

    @abc.abstractmethod
    def compute_qp_objective(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """Weighted rows ``(A (k, n), b (k,))`` of the cost ``||A qdd - b||^2``."""

    def compute_normal_equations(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """``(A^T A, A^T b)`` of :meth:`compute_qp_objective` (what the controller accumulates)."""
        A, b = self.compute_qp_objective(state)
        return A.T @ A, A.T @ b

    def compute_qp_hessian(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """The same objective as ``(H, c)``: cost ``0.5 qdd^T H qdd + c^T qdd`` (+ const)."""
        A, b = self.compute_qp_objective(state)
        return 2.0 * A.T @ A, -2.0 * A.T @ b
