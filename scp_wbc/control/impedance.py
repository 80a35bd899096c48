"""Cartesian impedance law (the ACP baseline's low-level controller)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from scp_wbc.control.state import RobotState


class CartesianImpedance:
    """``tau = J^T B (K B^T e_v - D B^T v) + h + N^T (k_ns (q_ns - q) - d_ns dq)``.

    ``e_v = [p_v - p; log3(R_v R^T)]`` is the world error to the virtual target (m, rad), ``B =
    diag(R_K, R_K)`` turns the stiffness frame's axes into world axes (``R_K`` world <- frame;
    the identity when no frame is given), ``K`` the per-axis stiffness (6,) along those axes given
    each tick, ``D = 2 zeta sqrt(K diag(B^T Lambda B))`` with ``Lambda = (J M^-1 J^T)^-1`` the
    task-space inertia, and ``N^T = I - J^T Jbar^T`` the dynamically consistent null-space
    projector (``Jbar = M^-1 J^T Lambda``). A stiffness given along the tool's axes is thus a
    full world stiffness ``R_K K R_K^T``, not its diagonal. The caller clips the result to the
    torque limits. After each call ``spring`` (``K B^T e_v``) and ``damping`` (``-D B^T v``) hold
    the two parts of the commanded wrench (6,) [N x3; N m x3] along the stiffness frame's axes.
    """

    def __init__(self, q_nullspace: np.ndarray, damping_ratio: float = 1.0, nullspace_stiffness: float = 10.0,
                 nullspace_damping: float | None = None) -> None:
        self.q_nullspace = np.asarray(q_nullspace, float).copy()
        self.damping_ratio = damping_ratio
        self.k_ns = nullspace_stiffness
        self.d_ns = 2.0 * np.sqrt(nullspace_stiffness) if nullspace_damping is None else nullspace_damping
        self.spring = np.zeros(6)
        self.damping = np.zeros(6)

    def compute(self, state: RobotState, target: np.ndarray, stiffness: np.ndarray,
                target_twist: np.ndarray | None = None, frame: np.ndarray | None = None) -> np.ndarray:
        """Joint torque (n,) N m for the virtual target pose ``target`` (4, 4) world, with
        ``stiffness`` (6,) [N/m x3; N m/rad x3] along the axes of ``frame`` (3, 3) world <- frame
        (``None``: world axes)."""
        J = state.J
        e = np.empty(6)
        e[:3] = target[:3, 3] - state.p
        e[3:] = pin.log3(target[:3, :3] @ state.R.T)
        Minv_JT = np.linalg.solve(state.M, J.T)
        Lambda = np.linalg.inv(J @ Minv_JT + 1e-6 * np.eye(6))
        K = np.asarray(stiffness, float)
        v = state.twist if target_twist is None else state.twist - target_twist
        if frame is None:
            D = 2.0 * self.damping_ratio * np.sqrt(K * np.maximum(np.diag(Lambda), 0.0))
            self.spring, self.damping = K * e, -D * v
            F = self.spring + self.damping
        else:
            B = np.zeros((6, 6))
            B[:3, :3] = B[3:, 3:] = np.asarray(frame, float)
            D = 2.0 * self.damping_ratio * np.sqrt(K * np.maximum(np.diag(B.T @ Lambda @ B), 0.0))
            self.spring, self.damping = K * (B.T @ e), -D * (B.T @ v)
            F = B @ (self.spring + self.damping)
        tau_ns = self.k_ns * (self.q_nullspace - state.q) - self.d_ns * state.dq
        Jbar = Minv_JT @ Lambda
        tau_ns = tau_ns - J.T @ (Jbar.T @ tau_ns)
        return J.T @ F + state.h + tau_ns
