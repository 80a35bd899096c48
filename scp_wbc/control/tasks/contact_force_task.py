"""Normal contact-force regulation: feed-forward plus PI with a leaky integrator."""

from __future__ import annotations

import numpy as np

from scp_wbc.control.state import RobotState
from scp_wbc.control.tasks.task import Task


class ContactForceTask(Task):
    """Press the tool along -n with a regulated normal force.

    Design: the force is not a QP objective. The task outputs a force command
    ``f_cmd = clip(f_ref + kp (f_ref - f_est) + ki I, 0, max_force)`` (N) with the leaky
    integral ``dI/dt = (f_ref - f_est) - leak I`` (``|ki I| <= integral_limit``), which the
    controller adds to the torque as ``tau_f = -J_v^T n f_cmd`` (the tool pushes on the surface
    with f_cmd along -n). Meanwhile the :class:`FrameTask` keeps only damping along n, so the
    tangential motion stays position-controlled. The torque limits of the QP include ``tau_f``.
    Until the estimate first reaches ``contact_threshold`` N (approach), the command is the
    feed-forward ``f_ref`` alone and the integral only leaks, so it cannot wind up in free space.

    The coordinate the force acts on is the tool's normal offset from the contact point:
    ``compute_error`` is ``[n . (p - p_c)]`` (m) and ``compute_jacobian`` its Jacobian ``n^T J_v``
    (1, n); :meth:`force_error` is ``f_ref - f_est`` (N).
    """

    name = "force"

    def __init__(self, force_ref: float = 10.0, kp: float = 0.3, ki: float = 8.0, leak: float = 0.5,
                 integral_limit: float = 10.0, max_force: float = 40.0, contact_threshold: float = 1.0) -> None:
        self.set_gains(force_ref, kp, ki, leak, integral_limit, max_force, contact_threshold)
        self.touched = False
        self.normal = np.array([0.0, 0.0, 1.0])
        self.point = np.zeros(3)
        self.force_estimate = 0.0
        self.integral = 0.0
        self.command = 0.0

    def set_gains(self, force_ref: float, kp: float, ki: float, leak: float, integral_limit: float,
                  max_force: float, contact_threshold: float = 1.0) -> None:
        self.force_ref = force_ref
        self.contact_threshold = contact_threshold
        self.kp, self.ki, self.leak = kp, ki, leak
        self.integral_limit, self.max_force = integral_limit, max_force

    def reset(self) -> None:
        self.integral = 0.0
        self.command = 0.0
        self.touched = False

    def set_contact(self, point: np.ndarray, normal: np.ndarray) -> None:
        """Contact point (3,) and unit surface normal (3,), world, normal on the free side."""
        self.point = point
        self.normal = normal

    def force_error(self) -> float:
        """``f_ref - f_est`` (N) at the last update."""
        return self.force_ref - self.force_estimate

    def update(self, force_estimate: float, dt: float, force_ref: float | None = None) -> float:
        """Advance the PI law by ``dt`` s with the estimated normal force (N); returns f_cmd (N)."""
        if force_ref is not None:
            self.force_ref = force_ref
        self.force_estimate = force_estimate
        err = self.force_ref - force_estimate
        if force_estimate >= self.contact_threshold:
            self.touched = True
        if not self.touched:
            self.integral -= dt * self.leak * self.integral
            self.command = min(max(self.force_ref, 0.0), self.max_force)
            return self.command
        self.integral += dt * (err - self.leak * self.integral)
        if self.ki > 0.0:
            lim = self.integral_limit / self.ki
            self.integral = min(max(self.integral, -lim), lim)
        f = self.force_ref + self.kp * err + self.ki * self.integral
        self.command = min(max(f, 0.0), self.max_force)
        return self.command

    def joint_torque(self, state: RobotState) -> np.ndarray:
        """Torque (n,) N m that makes the tool push with ``command`` N along -n."""
        return -(state.J[:3].T @ self.normal) * self.command

    def compute_error(self, state: RobotState) -> np.ndarray:
        return np.array([self.normal @ (state.p - self.point)])

    def compute_jacobian(self, state: RobotState) -> np.ndarray:
        return (self.normal @ state.J[:3])[None, :]

    def compute_qp_objective(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros((0, state.n)), np.zeros(0)
