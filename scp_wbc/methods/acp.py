"""ACP baseline (Hou et al., adaptive compliance policy): pose + stiffness + virtual target.

The policy's extra channels give, per intent, the normal stiffness ``k`` (N/m) and the
virtual-target offset ``(f / k)`` along the tool approach axis (world vector, m). Execution
interpolates the intents like :mod:`scp_wbc.methods.dp` and runs the controller's Cartesian
impedance law, pulling the tool towards ``p + offset`` with stiffness ``k`` along the tool z
axis and ``tangential_stiffness`` across it (rotational stiffness ``rotational_stiffness``). Predicted stiffness is held to
``stiffness_range`` (the label range of training) and the offset to ``max_offset`` m.
No surface model and no explicit force loop: contact force comes from the spring only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from scp_wbc.config import check_range
from scp_wbc.methods.base import Intents, Method, MethodError, RobotState, Segment, interpolate_waypoints
from scp_wbc.methods.dp import waypoints_after


@dataclass
class ACPConfig:
    """ACP's execution settings (a task file's ``acp:`` section, ``--method-option KEY=VALUE`` on
    top): the stiffness across the tool's z axis ``tangential_stiffness`` (N/m, both axes), in
    rotation ``rotational_stiffness`` (N m/rad), and the longest virtual-target offset
    ``max_offset`` (m). The stiffness along the tool's z is the policy's."""

    tangential_stiffness: float = 1500.0
    rotational_stiffness: float = 60.0
    max_offset: float = 0.05

    def validate(self, source: str) -> None:
        check_range(source, "acp.tangential_stiffness", self.tangential_stiffness, 0.0, None)
        check_range(source, "acp.rotational_stiffness", self.rotational_stiffness, 0.0, None)
        check_range(source, "acp.max_offset", self.max_offset, 0.0, None)


class ACPMethod(Method):
    """Intents + predicted stiffness / virtual-target offset -> Cartesian impedance references."""

    name = "acp"

    def __init__(self, dt: float = 1e-3, *, tangential_stiffness: float = ACPConfig.tangential_stiffness,
                 rotational_stiffness: float = ACPConfig.rotational_stiffness, default_stiffness: float = 1000.0,
                 stiffness_range: tuple[float, float] = (1.0, 1e4), max_offset: float = ACPConfig.max_offset) -> None:
        super().__init__(dt)
        self.k_range = (float(stiffness_range[0]), float(stiffness_range[1]))
        self.max_offset = float(max_offset)
        self.k_t = float(tangential_stiffness)
        self.k_rot = float(rotational_stiffness)
        self.k_default = float(default_stiffness)
        self._last_k = self.k_default
        self._last_offset = np.zeros(3)

    def reset(self, obs0: dict[str, Any] | None, robot_state: RobotState, t: float = 0.0) -> None:
        super().reset(obs0, robot_state, t)
        self._last_k = self.k_default
        self._last_offset = np.zeros(3)
        seg = self._segments[0]
        seg.stiffness = np.array([[self.k_t, self.k_t, self.k_default, self.k_rot, self.k_rot, self.k_rot]])
        seg.virtual_targets = seg.positions.copy()

    def plan(self, intents: Intents, robot_state: RobotState, t: float) -> Segment:
        if intents.stiffness is None or intents.target_offset is None:
            raise MethodError("acp: the policy predicts no stiffness / virtual-target channels; "
                              "train it with extra_channels including 'stiffness' and 'vt_offset'")
        # the network's outputs are held to the range of the labels it learned (Hou et al.'s k_min..k_max)
        k_all = np.clip(np.asarray(intents.stiffness, float).reshape(-1), *self.k_range)
        off_all = np.asarray(intents.target_offset, float).reshape(-1, 3)
        norm = np.linalg.norm(off_all, axis=1, keepdims=True)
        off_all = off_all * np.minimum(1.0, self.max_offset / np.maximum(norm, 1e-12))
        p0, q0, _, _ = self.reference_state(t)
        cur = self.active_segment(t)
        if cur.stiffness is not None and cur.virtual_targets is not None:
            i = cur.index(t)
            self._last_k = float(cur.stiffness[i, 2])
            self._last_offset = cur.virtual_targets[i] - cur.positions[i]
        times, pos, quats = waypoints_after(intents, t, p0, q0)
        keep = intents.times > t + 1e-3
        if not np.any(keep):
            keep[-1] = True
        k_wp = np.concatenate([[self._last_k], k_all[keep]])
        off_wp = np.concatenate([self._last_offset[None], off_all[keep]])
        seg = interpolate_waypoints(times, pos, quats, t, self.dt)
        ts = seg.t0 + self.dt * np.arange(len(seg))
        k = np.interp(ts, times, k_wp)
        off = np.stack([np.interp(ts, times, off_wp[:, i]) for i in range(3)], axis=1)
        K = np.empty((len(seg), 6))
        K[:, 0:2] = self.k_t
        K[:, 2] = k
        K[:, 3:] = self.k_rot
        seg.stiffness = K
        seg.virtual_targets = seg.positions + off
        seg.intents = intents
        return self.queue(seg)

    def controller_overrides(self) -> dict[str, Any]:
        return {"mode": "impedance"}
