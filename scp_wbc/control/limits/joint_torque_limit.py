"""Joint torque limits: the torque is linear in qdd through the rigid-body dynamics."""

from __future__ import annotations

import numpy as np

from scp_wbc.control.limits.limit import Bounds, Limit
from scp_wbc.control.state import RobotState


class JointTorqueLimit(Limit):
    """``|M qdd + h + bias| <= (1 - margin) tau_max`` where ``bias`` holds the torque terms
    outside the QP (force feed-forward ``-J^T n f``, damping compensation). Rows C = M (N m)."""

    name = "torque"

    def __init__(self, tau_max: np.ndarray, margin: float = 0.02) -> None:
        self.tau_lim = (1.0 - margin) * np.asarray(tau_max, float)

    def compute_bounds(self, state: RobotState, dt: float, bias: np.ndarray | None = None) -> Bounds:
        b = state.h if bias is None else state.h + bias
        return Bounds(state.M, -self.tau_lim - b, self.tau_lim - b)
