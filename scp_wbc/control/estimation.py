"""Contact-force estimation from joint torques: a generalised momentum observer."""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dposv
import pinocchio as pin

from scp_wbc.control.state import RobotState
from scp_wbc.robot import RobotModel


class MomentumObserver:
    """External joint torque from the generalised momentum ``p = M dq`` (De Luca et al.).

    ``r = K_o (p - p0 - integral(tau + C^T dq - g - D dq + r) dt)`` converges to the external joint
    torque ``tau_ext`` with bandwidth ``K_o`` (1/s), using only the controller's own rigid-body
    model (``D`` is the model's viscous joint damping, if enabled). The external force at the tool
    is ``F = (J J^T + lambda^2 I)^-1 J r`` (damped pseudo-inverse of J^T; J the 3xn linear part if
    ``force_only``, else the 6xn Jacobian giving [force; torque]) in world axes: the force the
    environment applies on the tool.

    :meth:`tare` (call in free space, before contact) explains the current residual ``r0`` as a
    model error that follows the configuration: ``r0 ~= Y(q0) theta`` with the regressor
    ``Y(q) = [g(q), J_v(q)^T e_z]`` (a scale error of the gravity torques, and an unmodelled point
    mass at the tool), least squares, plus a constant remainder. From then on
    ``external_torque = r - Y(q) theta - (r0 - Y(q0) theta)`` (``residual`` stays raw).
    """

    def __init__(self, robot: RobotModel, gain: float = 60.0, pinv_damping: float = 1e-3,
                 force_only: bool = True, model_joint_damping: bool = True) -> None:
        self.model = robot.model
        self.data = robot.model.createData()
        self.n = robot.n
        self.damping = robot.damping.copy() if model_joint_damping else np.zeros(self.n)
        self.gain, self.pinv_damping, self.force_only = gain, pinv_damping, force_only
        self.residual = np.zeros(self.n)
        self.offset = np.zeros(self.n)
        self.theta = np.zeros(2)
        self.external_torque = np.zeros(self.n)
        self.wrench = np.zeros(6)
        self._integral = np.zeros(self.n)
        self._p0: np.ndarray | None = None

    def reset(self) -> None:
        """Restart; the next :meth:`update` takes the momentum as p0."""
        self._p0 = None
        self._integral[:] = 0.0
        self.residual[:] = 0.0
        self.offset[:] = 0.0
        self.theta[:] = 0.0
        self.wrench[:] = 0.0

    @staticmethod
    def _regressor(state: RobotState) -> np.ndarray:
        Y = np.empty((state.n, 2))
        Y[:, 0] = state.g
        Y[:, 1] = state.J[2]
        return Y

    def tare(self, state: RobotState) -> None:
        """Take the current residual as zero external torque (free space, before contact); see the class doc."""
        Y = self._regressor(state)
        scale = np.maximum(np.linalg.norm(Y, axis=0), 1e-9)
        self.theta = np.linalg.lstsq(Y / scale, self.residual, rcond=None)[0] / scale
        self.offset = self.residual - Y @ self.theta

    def update(self, state: RobotState, tau_measured: np.ndarray, dt: float) -> np.ndarray:
        """Advance by ``dt`` s with the joint torque applied over the last period (N m); returns r (n,)."""
        q, dq = state.q, state.dq
        p = state.M @ dq
        if self._p0 is None:
            self._p0 = p.copy()
            self._integral[:] = 0.0
            self.residual[:] = 0.0
        else:
            C = pin.computeCoriolisMatrix(self.model, self.data, q, dq)
            beta = state.g - C.T @ dq + self.damping * dq
            self._integral += (tau_measured - beta + self.residual) * dt
            self.residual = self.gain * (p - self._p0 - self._integral)
        self.external_torque = self.residual - self.offset
        if self.theta.any():
            self.external_torque -= self.theta[0] * state.g + self.theta[1] * state.J[2]
        J = state.J[:3] if self.force_only else state.J
        lam2 = self.pinv_damping**2
        A = J @ J.T
        A.flat[:: A.shape[0] + 1] += lam2
        F = dposv(A, J @ self.external_torque)[1]
        self.wrench[: F.shape[0]] = F
        if self.force_only:
            self.wrench[3:] = 0.0
        return self.residual

    @property
    def force(self) -> np.ndarray:
        """(3,) estimated external force on the tool, world (N)."""
        return self.wrench[:3]

    def normal_force(self, normal: np.ndarray) -> float:
        """Estimated normal contact force (N) along the surface normal ``normal`` (free side)."""
        return float(self.wrench[:3] @ normal)
