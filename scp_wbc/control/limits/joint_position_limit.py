"""Joint position limits with a viability (braking-distance) margin."""

from __future__ import annotations

import numpy as np

from scp_wbc.control.limits.limit import Bounds, DisturbedLimit
from scp_wbc.control.state import RobotState


class JointPositionLimit(DisturbedLimit):
    """Keep every joint able to stop before ``[q_min + margin, q_max - margin]``.

    With distance ``d = q_max - margin - q`` to the upper limit, velocity ``dq`` and braking
    deceleration ``a_b = brake_fraction * a_max``, the velocity after one period must still allow a
    stop: ``dq + dt qdd <= sqrt(2 a_b max(d - dt dq, 0))``; and the next position must stay inside:
    ``qdd <= (d - dt dq) / dt^2`` (semi-implicit Euler step). The lower limit is mirrored. Box bounds on qdd (rad/s^2).

    A joint already inside the margin (or beyond the limit) is never asked to decelerate harder
    than ``a_max``: the upper bound is at least ``-a_max`` (lower bound at most ``+a_max``), so the
    bounds stay achievable and the joint is pushed back out.

    :meth:`set_disturbance` gives the joint acceleration the QP's ``qdd`` does not contain (rad/s^2:
    an external torque, a force feed-forward, through ``M^-1``). The bounds then hold for
    ``qdd + disturbance``: a part that drives a joint towards a limit is braked against (the QP may
    then ask for more than ``a_max``: the extra torque cancels the disturbance), and one that
    drives it away is not relied on.
    """

    name = "position"

    def __init__(self, q_min: np.ndarray, q_max: np.ndarray, a_max: np.ndarray, margin: float = 0.05,
                 brake_fraction: float = 0.5) -> None:
        self.q_lo = np.asarray(q_min, float) + margin
        self.q_hi = np.asarray(q_max, float) - margin
        self.a_brake = brake_fraction * np.asarray(a_max, float)
        self.a_max = np.asarray(a_max, float)
        self.disturbance = None

    def compute_bounds(self, state: RobotState, dt: float, bias: np.ndarray | None = None) -> Bounds:
        q, dq = state.q, state.dq
        d_up = self.q_hi - q - dt * dq
        d_lo = q + dt * dq - self.q_lo
        two_ab = 2.0 * self.a_brake
        upper = np.minimum((np.sqrt(two_ab * np.maximum(d_up, 0.0)) - dq) / dt, d_up / dt**2)
        lower = np.maximum((-np.sqrt(two_ab * np.maximum(d_lo, 0.0)) - dq) / dt, -d_lo / dt**2)
        upper = np.maximum(upper, -self.a_max)
        lower = np.minimum(lower, self.a_max)
        lower, upper = self._brace(lower, upper)
        mid = 0.5 * (upper + lower)
        bad = lower > upper
        upper = np.where(bad, mid, upper)
        lower = np.where(bad, mid, lower)
        return Bounds(None, lower, upper)
