"""MDP baseline (Scheikl et al.): movement primitives fitted to the raw intents.

The intents after the take-over time are learned by the same AL-DMP + Geo-DMP pair as SCP
and rolled out from the current reference state, so motion is smooth; but the intents are
not mapped on any surface model and the controller runs without force regulation or normal
alignment (world-frame pose tracking only).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from scp_wbc.methods.base import Intents, Method, RobotState, Segment
from scp_wbc.methods.primitive import PrimitiveConfig, dmp_segment


@dataclass
class MDPConfig:
    """MDP's settings: how the raw intents are executed (``--method-option primitive.KEY=VALUE``)."""

    primitive: PrimitiveConfig = field(default_factory=PrimitiveConfig)


class MDPMethod(Method):
    """Raw intents -> PoseDMP -> pose references; position control only."""

    name = "mdp"

    def __init__(self, dt: float = 1e-3, primitive: PrimitiveConfig | None = None) -> None:
        super().__init__(dt)
        self.primitive = primitive or PrimitiveConfig()

    def plan(self, intents: Intents, robot_state: RobotState, t: float) -> Segment:
        start = self.reference_state(t)
        keep = intents.times > t + 1e-3
        if keep.sum() < 2:
            keep[-2:] = True
        t0 = time.perf_counter()
        seg = dmp_segment(intents.times[keep], intents.positions[keep], intents.quats[keep], t, start, self.dt,
                          self.primitive)
        seg.info["timing"] = {"dmp_fit": time.perf_counter() - t0}
        seg.intents = intents
        return self.queue(seg)

    def controller_overrides(self) -> dict[str, Any]:
        return {"frame": {"frame": "world"}, "force": {"active": False},
                "normal_alignment": {"active": False}}
