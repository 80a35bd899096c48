"""Selective damping of the joint motions that a near-singular tool Jacobian makes expensive."""

from __future__ import annotations

import numpy as np

from scp_wbc.control.state import RobotState
from scp_wbc.control.tasks.task import Task


class SingularityDampingTask(Task):
    """Damped least squares near a singularity, along the singular directions only.

    With the tool Jacobian ``J = U diag(sigma) V^T`` (6 x n, LOCAL_WORLD_ALIGNED, rows [v; w]),
    every right singular vector ``v_i`` whose ``sigma_i`` is below ``threshold`` gets the row
    ``sqrt(w_i) v_i^T (qdd + kd dq) ~= 0`` (``kd = 0``: plain damped least squares on the
    acceleration) with the variable damping of Nakamura and Hanafusa::

        w_i = weight * (1 - (sigma_i / threshold)^2)

    Near a singularity the tool task asks for joint accelerations ~ 1 / sigma_i along ``v_i``
    (the iiwa's shoulder and wrist near q2 = q6 = 0 counter-rotate joints 1 / 3 and 5 / 7); the
    row bounds them to about ``b / (2 sqrt(w_i))``, so the joints run less into their velocity
    limits, where the least-squares compromise gives up the other rows (the tool's distance to
    the surface) too. The price is a tracking error along that one direction. Away from every
    singularity (all ``sigma_i >= threshold``) the task adds nothing at all.

    ``weight`` is in the units of the tool task's Hessian (m^2 per rad^2, like ``J^T J``);
    ``threshold`` in the Jacobian's mixed units (m/rad and 1); ``kd`` 1/s.
    """

    name = "singularity"

    def __init__(self, threshold: float = 0.1, weight: float = 0.01, kd: float = 0.0) -> None:
        self.threshold, self.weight, self.kd = threshold, weight, kd
        self.sigma_min = float("inf")  # smallest singular value of J at the last call

    def compute_error(self, state: RobotState) -> np.ndarray:
        """Joint velocity (rad/s) along each damped direction (empty when none is damped)."""
        V, _ = self._directions(state)
        return V @ state.dq

    def compute_jacobian(self, state: RobotState) -> np.ndarray:
        """``V_damped`` (k, n): the derivative of :meth:`compute_error` w.r.t. the velocity."""
        return self._directions(state)[0]

    def _directions(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """(damped right singular vectors (k, n), their weights (k,)); k = 0 away from singularities."""
        sigma = np.linalg.svd(state.J, compute_uv=False)
        self.sigma_min = float(sigma[-1])
        if self.sigma_min >= self.threshold:
            return np.zeros((0, state.n)), np.zeros(0)
        # rows of Vt past len(sigma) span J's null space (one for a 7-joint arm): the posture
        # task's, not damped here
        _, sigma, Vt = np.linalg.svd(state.J)
        low = np.flatnonzero(sigma < self.threshold)
        return Vt[low], self.weight * (1.0 - (sigma[low] / self.threshold) ** 2)

    def compute_qp_objective(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        V, w = self._directions(state)
        r = np.sqrt(w)[:, None]
        return r * V, -(r * V) @ (self.kd * state.dq)

    def compute_normal_equations(self, state: RobotState) -> tuple[np.ndarray, np.ndarray] | None:
        """``(A^T A, A^T b)``, or None when no singular value is below the threshold."""
        V, w = self._directions(state)
        if not len(w):
            return None
        AtA = (V.T * w) @ V
        return AtA, AtA @ (-self.kd * state.dq)
