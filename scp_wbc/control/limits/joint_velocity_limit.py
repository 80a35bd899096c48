"""Joint velocity limits."""

from __future__ import annotations

import numpy as np

from scp_wbc.control.limits.limit import Bounds, DisturbedLimit
from scp_wbc.control.state import RobotState


class JointVelocityLimit(DisturbedLimit):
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
        self.disturbance = None

    def compute_bounds(self, state: RobotState, dt: float, bias: np.ndarray | None = None) -> Bounds:
        lower, upper = self._brace((-self.v_lim - state.dq) / dt, (self.v_lim - state.dq) / dt)
        return Bounds(None, lower, upper)
