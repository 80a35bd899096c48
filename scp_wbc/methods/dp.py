"""DP baseline: the policy's intents executed directly as pose references.

Waypoints are the intents whose time lies after the take-over time ``t``, preceded by the
current reference at ``t``; positions are interpolated linearly and orientations by slerp
at the controller rate. No surface model, no force task, no normal alignment: the
controller tracks the poses in the world frame (Chi et al.'s execution of a diffusion policy).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scp_wbc import quaternion as qt
from scp_wbc.methods.base import Intents, Method, RobotState, Segment, interpolate_waypoints


def waypoints_after(intents: Intents, t: float, p0: np.ndarray, q0: np.ndarray,
                    min_gap: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intents whose time is after ``t`` (by ``min_gap`` s), preceded by the pose ``(p0, q0)`` at ``t``."""
    keep = intents.times > t + min_gap
    if not np.any(keep):
        keep[-1] = True
        times = np.array([t, t + max(min_gap, 0.1)])
    else:
        times = np.concatenate([[t], intents.times[keep]])
    pos = np.concatenate([p0[None], intents.positions[keep]])
    quats = qt.make_continuous(np.concatenate([q0[None], intents.quats[keep]]))
    return times, pos, quats


class DPMethod(Method):
    """Intents -> linearly interpolated pose references; position control only."""

    name = "dp"

    def plan(self, intents: Intents, robot_state: RobotState, t: float) -> Segment:
        p0, q0, _, _ = self.reference_state(t)
        times, pos, quats = waypoints_after(intents, t, p0, q0)
        seg = interpolate_waypoints(times, pos, quats, t, self.dt)
        seg.intents = intents
        return self.queue(seg)

    def controller_overrides(self) -> dict[str, Any]:
        return {"frame": {"frame": "world"}, "force": {"active": False},
                "normal_alignment": {"active": False}}
