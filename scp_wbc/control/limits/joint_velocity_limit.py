"""Joint velocity limits."""

from __future__ import annotations

import numpy as np

from scp_wbc.control.limits.limit import Bounds, Limit
from scp_wbc.control.state import RobotState


class JointVelocityLimit(Limit):
    """``|dq + dt qdd| <= (1 - margin) v_max``: box bounds on qdd (rad/s^2).

    :meth:`set_disturbance` gives the joint acceleration the QP's ``qdd`` does not contain (rad/s^2,
    as for :class:`~scp_wbc.control.limits.JointPositionLimit`). The bounds then hold for
    ``qdd + disturbance``: a part that speeds a joint up towards ``+v`` lowers the upper bound by as
    much, one towards ``-v`` raises the lower bound; neither side relies on a part that would slow
    the joint down.
    """

    name = "velocity"

    def __init__(self, v_max: np.ndarray, margin: float = 0.05) -> None:
        self.v_lim = (1.0 - margin) * np.asarray(v_max, float)
        self.disturbance: np.ndarray | None = None

    def set_disturbance(self, accel: np.ndarray | None) -> None:
        """Joint acceleration (n,) rad/s^2 added to the QP's ``qdd`` this tick; None: none."""
        self.disturbance = None if accel is None else np.asarray(accel, float)

    def compute_bounds(self, state: RobotState, dt: float, bias: np.ndarray | None = None) -> Bounds:
        lower = (-self.v_lim - state.dq) / dt
        upper = (self.v_lim - state.dq) / dt
        if self.disturbance is not None:
            upper = upper - np.maximum(self.disturbance, 0.0)
            lower = lower - np.minimum(self.disturbance, 0.0)
        return Bounds(None, lower, upper)
