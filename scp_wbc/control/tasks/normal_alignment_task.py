"""Tool z axis aligned with the inward surface normal (2 DoF; rotation about the normal free)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from scp_wbc.control.config import critically_damped
from scp_wbc.control.state import RobotState
from scp_wbc.control.tasks.task import Task


_EYE3 = np.eye(3)


class NormalAlignmentTask(Task):
    """Align the tool axis ``a`` (tool +z, world) with ``b = -n``.

    Error ``e = T^T (a x b)`` (2,), with T = [t1 t2] the surface tangents: zero when a = b, and
    blind to rotations about n. With ``w`` the tool angular velocity (world),
    ``de/dt = T^T (a b^T - (a.b) I) w``, so ``J_e = T^T (a b^T - (a.b) I) J_w``; the drift of the
    objective ``J_e qdd + T^T ((dJ dq)_w x a + w x (w x a)) x b`` is exact.
    """

    name = "normal_alignment"

    def __init__(self, weight: float = 1.0, kp: float = 400.0, kd: float | None = None) -> None:
        self.set_gains(weight, kp, kd)
        self.normal = np.array([0.0, 0.0, 1.0])
        self.tangents = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
        self._Tt = np.ascontiguousarray(self.tangents.T)

    def set_gains(self, weight: float, kp: float, kd: float | None = None) -> None:
        self.weight = weight
        self.kp = kp
        self.kd = critically_damped(kp, kd)

    def set_surface_rotation(self, R: np.ndarray) -> None:
        """Surface frame (3, 3) with columns (t1, t2, n), world."""
        self.normal = R[:, 2]
        self.tangents = R[:, :2]
        self._Tt = np.ascontiguousarray(R[:, :2].T)

    def _operator(self, state: RobotState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = state.R[:, 2]
        b = -self.normal
        L = np.outer(a, b)
        L -= float(a @ b) * _EYE3
        return a, b, self.tangents.T @ L

    def compute_error(self, state: RobotState) -> np.ndarray:
        return self.tangents.T @ (pin.skew(state.R[:, 2]) @ -self.normal)

    def compute_jacobian(self, state: RobotState) -> np.ndarray:
        return self._operator(state)[2] @ state.J[3:]

    def compute_qp_objective(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        a = state.R[:, 2]
        b = -self.normal
        Tt = self._Tt
        TL = np.outer(Tt @ a, b)
        TL -= float(a @ b) * Tt  # T^T (a b^T - (a.b) I)
        Je = TL @ state.J[3:]
        w = state.twist[3:]
        skew_a = pin.skew(a)
        e = Tt @ (skew_a @ b)
        self.last_error = e
        de = TL @ w
        skew_w = pin.skew(w)
        adot = skew_w @ a
        u = skew_w @ adot - skew_a @ state.dJdq[3:]  # (dJ dq)_w x a + w x (w x a)
        drift = Tt @ (pin.skew(u) @ b)
        s = np.sqrt(self.weight)
        return s * Je, s * (-self.kp * e - self.kd * de - drift)

    def angle_error(self, state: RobotState) -> float:
        """Angle (rad) between the tool axis and -n."""
        c = float(np.clip(-state.R[:, 2] @ self.normal, -1.0, 1.0))
        return float(np.arccos(c))
