"""Tool pose tracking at the acceleration level."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from scp_wbc.control.config import critically_damped
from scp_wbc.control.state import RobotState
from scp_wbc.control.tasks.task import Task


class FrameTask(Task):
    """Track a tool pose, velocity and acceleration reference.

    Error (world): ``e = [p - p_ref; log3(R R_ref^T)]`` (m, rad), then expressed in the task
    frame ``F`` (world, or the surface frame with columns t1, t2, n): ``e_F = diag(F^T, F^T) e``.
    QP objective (classical tool acceleration ``a = J qdd + dJ dq``)::

        || W F^T (J qdd + dJ dq - (a_ref + Kd (v_ref - v) - Kp e)) ||^2

    with per-row weights W = sqrt([w_t, w_t, w_n, w_o, w_o, w_o]) times the mask. When
    ``normal_free`` is set (force control), the normal row's target becomes pure damping
    ``-normal_damping * v_n`` and the surface frame is used for the position rows whatever ``frame`` says.

    Speed bound: the target is ``a_ref + Kd (v_des - v)`` with the desired velocity
    ``v_des = v_ref - (Kp / Kd) e`` (the same law). Where ``|v_des|`` of the linear (angular) block
    exceeds ``max_linear_speed`` m/s (``max_angular_speed`` rad/s), that block of ``v_des`` and
    of ``a_ref`` is scaled down to it, so a reference that jumps or spins faster than the arm can
    follow is chased at a bounded speed instead of driving the joints into their velocity limits.
    """

    name = "frame"

    def __init__(self, weight_tangential: float = 1.0, weight_normal: float = 1.0,
                 weight_orientation: float = 0.5, kp_position: float = 400.0, kd_position: float | None = None,
                 kp_orientation: float = 400.0, kd_orientation: float | None = None,
                 frame: str = "world", mask: np.ndarray | list[bool] | None = None) -> None:
        self.frame = frame
        self.set_gains(weight_tangential, weight_normal, weight_orientation, kp_position, kd_position,
                       kp_orientation, kd_orientation, mask)
        self.pose_ref = np.eye(4)
        self.twist_ref = np.zeros(6)
        self.accel_ref = np.zeros(6)
        self.surface_R: np.ndarray | None = None
        self.normal_free = False
        self.normal_damping = 30.0
        self.last_error = np.zeros(6)
        self.max_linear_speed: float | None = None
        self.max_angular_speed: float | None = None
        self.saturated = False  # the last objective had its desired velocity scaled down
        self._R6 = np.zeros((6, 6))

    def set_gains(self, weight_tangential: float, weight_normal: float, weight_orientation: float,
                  kp_position: float, kd_position: float | None, kp_orientation: float,
                  kd_orientation: float | None, mask=None) -> None:
        mask = np.ones(6, bool) if mask is None else np.asarray(mask, bool)
        self.mask = mask
        self.weights = np.sqrt(np.array([weight_tangential, weight_tangential, weight_normal,
                                         weight_orientation, weight_orientation, weight_orientation])) * mask
        kdp = critically_damped(kp_position, kd_position)
        kdo = critically_damped(kp_orientation, kd_orientation)
        self.kp = np.array([kp_position] * 3 + [kp_orientation] * 3)
        self.kd = np.array([kdp] * 3 + [kdo] * 3)
        self._kp_over_kd = np.where(self.kd > 0.0, self.kp / np.maximum(self.kd, 1e-300), 0.0)

    def set_target(self, pose: np.ndarray, twist: np.ndarray | None = None, accel: np.ndarray | None = None) -> None:
        """Reference pose (4, 4) world, twist (6,) [v; w] world, classical acceleration (6,)."""
        self.pose_ref = pose
        self.twist_ref = np.zeros(6) if twist is None else twist
        self.accel_ref = np.zeros(6) if accel is None else accel

    def set_surface_rotation(self, R: np.ndarray | None) -> None:
        """Surface frame (3, 3), columns (t1, t2, n), world; ``None`` when no surface is known."""
        self.surface_R = R

    def _frame(self) -> np.ndarray | None:
        if self.surface_R is not None and (self.frame == "surface" or self.normal_free):
            return self.surface_R
        return None

    def _world_error(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        Re = state.R @ self.pose_ref[:3, :3].T
        e = np.empty(6)
        e[:3] = state.p - self.pose_ref[:3, 3]
        e[3:] = pin.log3(Re)
        return e, Re

    @staticmethod
    def _rotate(F: np.ndarray | None, x: np.ndarray) -> np.ndarray:
        if F is None:
            return x
        out = np.empty_like(x)
        out[:3] = F.T @ x[:3]
        out[3:] = F.T @ x[3:]
        return out

    def compute_error(self, state: RobotState) -> np.ndarray:
        return self._rotate(self._frame(), self._world_error(state)[0])

    def compute_jacobian(self, state: RobotState) -> np.ndarray:
        e, Re = self._world_error(state)
        Je = np.empty((6, state.n))
        Je[:3] = state.J[:3]
        Je[3:] = pin.Jlog3(Re) @ Re.T @ state.J[3:]
        return self._rotate(self._frame(), Je)

    def compute_qp_objective(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        e, _ = self._world_error(state)
        self.last_error = e
        F = self._frame()
        target = self._target(e, state)
        w = self.weights
        if F is None:
            return state.J * w[:, None], target * w
        R6 = self._R6
        R6[:3, :3] = F.T
        R6[3:, 3:] = F.T
        A = R6 @ state.J
        target = R6 @ target
        if self.normal_free:
            n = F[:, 2]
            target[2] = -self.normal_damping * float(n @ state.twist[:3]) - float(n @ state.dJdq[:3])
        A *= w[:, None]
        target *= w
        return A, target

    def set_speed_limits(self, linear: float | None, angular: float | None) -> None:
        """Bound on the desired tool speed: linear (m/s) and angular (rad/s); None: unbounded."""
        self.max_linear_speed = None if linear is None else float(linear)
        self.max_angular_speed = None if angular is None else float(angular)

    def _target(self, e: np.ndarray, state: RobotState) -> np.ndarray:
        """World tool-acceleration target minus ``dJ dq`` (see the speed bound in the class doc).

        A block with ``kd = 0`` (pure stiffness) has no desired velocity and is not bounded.
        """
        kp, kd = self.kp, self.kd
        target = self.accel_ref + kd * (self.twist_ref - state.twist) - kp * e - state.dJdq
        self.saturated = False
        if self.max_linear_speed is None and self.max_angular_speed is None:
            return target
        v_des = self.twist_ref - self._kp_over_kd * e
        v = v_des.tolist()
        for i0, vmax in ((0, self.max_linear_speed), (3, self.max_angular_speed)):
            if vmax is None or kd[i0] <= 0.0:
                continue
            speed = math.sqrt(v[i0] * v[i0] + v[i0 + 1] * v[i0 + 1] + v[i0 + 2] * v[i0 + 2])
            if speed > vmax:
                sl = slice(i0, i0 + 3)
                scale = vmax / speed
                target[sl] = (self.accel_ref[sl] * scale + kd[sl] * (v_des[sl] * scale - state.twist[sl])
                              - state.dJdq[sl])
                self.saturated = True
        return target

    def position_error(self, state: RobotState) -> float:
        """Tool position error norm (m)."""
        return float(np.linalg.norm(state.p - self.pose_ref[:3, 3]))

    def orientation_error(self, state: RobotState) -> float:
        """Tool orientation error angle (rad)."""
        return float(np.linalg.norm(pin.log3(state.R @ self.pose_ref[:3, :3].T)))
