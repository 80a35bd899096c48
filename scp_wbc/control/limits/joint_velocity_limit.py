"""Joint velocity limits."""

from __future__ import annotations

import numpy as np

from scp_wbc.control.limits.limit import Bounds, Limit
from scp_wbc.control.state import RobotState


class JointVelocityLimit(Limit):
    """``|dq + dt qdd| <= (1 - margin) v_max``: box bounds on qdd (rad/s^2)."""

    name = "velocity"

    def __init__(self, v_max: np.ndarray, margin: float = 0.05) -> None:
        self.v_lim = (1.0 - margin) * np.asarray(v_max, float)

    def compute_bounds(self, state: RobotState, dt: float, bias: np.ndarray | None = None) -> Bounds:
        return Bounds(None, (-self.v_lim - state.dq) / dt, (self.v_lim - state.dq) / dt)
