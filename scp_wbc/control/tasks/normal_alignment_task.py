"""Tool z axis aligned with the inward surface normal (2 DoF; rotation about the normal free)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from scp_wbc.control.config import critically_damped
from scp_wbc.control.state import RobotState
from scp_wbc.control.tasks.task import Task


class NormalAlignmentTask(Task):
    """Align the tool axis ``a`` (tool +z, world) with ``b = -n``.

    Error ``e = T^T (a x b)`` (2,), with T = [t1 t2] the surface tangents (n = t1 x t2): zero when
    a = b and blind to rotations about n. By the triple product ``t . (a x b) = a . (b x t)`` this is
    ``e = P a`` with the constant rows ``P = [-t2; t1]``. With the tool angular velocity ``w``
    (world), ``de/dt = P (w x a) = -P [a]x w``, so ``J_e = -P [a]x J_w``, and the acceleration is
    exactly ``J_e qdd + P (-[a]x (dJ dq)_w + w x (w x a))``.
    QP objective: ``|| sqrt(w) (e_ddot - (-Kp e - Kd e_dot)) ||^2``.

    The normal turns under a tool that slides over a curved surface. :meth:`set_reference_rates`
    gives the rate at which the alignment target (the frame t1, t2, n) turns, ``w_r`` and
    ``alpha_r`` (world): the reference's angular velocity and acceleration. With the rows p_i of P
    turning with it (``dp_i/dt = w_r x p_i``) and ``dw = w - w_r``, exactly::

        e_dot = P (dw x a)
        e_ddot = P ((J_w qdd + (dJ dq)_w - alpha_r) x a) + P ((dw x a) x w_r) + P (dw x (w x a))

    so the damping acts on the tool's rate relative to the target and a tool that turns with it
    has nothing to correct. Only components about axes normal to ``a`` count. With ``w_r = alpha_r
    = 0`` (the default) this is the still target above; then a reference that tilts at 1 rad/s
    over a curved surface is braked by ``Kd`` x 1 rad/s against the frame task that follows it.
    """

    name = "normal_alignment"

    def __init__(self, weight: float = 1.0, kp: float = 400.0, kd: float | None = None) -> None:
        self.set_gains(weight, kp, kd)
        self.set_surface_rotation(np.eye(3))
        self.last_error = np.zeros(2)
        self.set_reference_rates()

    def set_reference_rates(self, omega: np.ndarray | None = None, alpha: np.ndarray | None = None) -> None:
        """Angular velocity (3,) rad/s and acceleration (3,) rad/s^2 (world) of the alignment
        target; None is zero (a still target)."""
        self._still = omega is None and alpha is None
        self.omega_ref = np.zeros(3) if omega is None else np.asarray(omega, float)
        self.alpha_ref = np.zeros(3) if alpha is None else np.asarray(alpha, float)

    def set_gains(self, weight: float, kp: float, kd: float | None = None) -> None:
        self.weight = weight
        self.kp = kp
        self.kd = critically_damped(kp, kd)

    def set_surface_rotation(self, R: np.ndarray) -> None:
        """Surface frame (3, 3) with columns (t1, t2, n), world."""
        self.normal = R[:, 2]
        self.tangents = R[:, :2]
        P = np.empty((2, 3))
        P[0] = R[:, 1]
        P[0] *= -1.0
        P[1] = R[:, 0]
        self._P = P

    def compute_error(self, state: RobotState) -> np.ndarray:
        return self._P @ state.R[:, 2]

    def compute_jacobian(self, state: RobotState) -> np.ndarray:
        return -(self._P @ pin.skew(state.R[:, 2])) @ state.J[3:]

    def compute_qp_objective(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        P = self._P
        a = state.R[:, 2]
        PA = P @ pin.skew(a)
        w = state.twist[3:]
        Je = PA @ state.J[3:]  # = -J_e
        e = P @ a
        self.last_error = e
        if self._still:  # (the same floating-point operations as before the turning target)
            de = PA @ w  # = -e_dot
            skew_w = pin.skew(w)
            drift = P @ (skew_w @ (skew_w @ a)) - PA @ state.dJdq[3:]
        else:
            dw = w - self.omega_ref
            de = PA @ dw
            turning = np.cross(np.cross(dw, a), self.omega_ref) + np.cross(dw, np.cross(w, a))
            drift = P @ turning - PA @ (state.dJdq[3:] - self.alpha_ref)
        s = np.sqrt(self.weight)
        # rows for J_e qdd ~ -Kp e - Kd e_dot - drift, written with -J_e
        return -s * Je, s * (self.kd * de - self.kp * e - drift)

    def angle_error(self, state: RobotState) -> float:
        """Angle (rad) between the tool axis and -n."""
        c = float(np.clip(-state.R[:, 2] @ self.normal, -1.0, 1.0))
        return float(np.arccos(c))
