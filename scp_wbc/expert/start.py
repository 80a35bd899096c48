"""Where a demonstration starts: the task's approach pose, or one drawn above the surface.

Every episode of a dataset recorded with the defaults starts with the tool at the task's approach
pose (``approach:`` in the task file, above the surface's centre). A learned policy then never
sees the operator start from anywhere else, while in closed loop it must often come back to the
surface from wherever it lifted the tool (a stain left after its strokes). :class:`StartSpread`
starts a share of the episodes with the tool above a point drawn over the stain region instead,
at a drawn height, in the approach pose's orientation (tool z along -normal, the squeegee at its
nominal tilt); the operator plans from there as from the approach pose.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np

from scp_wbc.config import ConfigError, check_range


@dataclass
class StartSpread:
    """Start poses drawn above the surface (``scp-wbc demos --start-spread``).

    Attributes:
        fraction: share of the episodes (0-1) that start at a drawn pose; the others start at the
            task's approach pose. 0: every episode starts at the approach pose.
        height: (min, max) height of the tool point above the surface along its normal, m.
    """

    fraction: float = 0.0
    height: tuple[float, float] = (0.02, 0.12)

    def validate(self, source: str = "--start-spread") -> None:
        check_range(source, "fraction", self.fraction, 0.0, 1.0)
        lo, hi = (float(v) for v in self.height)
        if not (0.0 < lo <= hi <= 0.5):
            raise ConfigError(f"{source}: height: expected 0 < min <= max <= 0.5 m, got {(lo, hi)}")

    @property
    def active(self) -> bool:
        return self.fraction > 0.0

    def to_json(self) -> dict[str, Any]:
        return {"fraction": float(self.fraction), "height": [float(v) for v in self.height]}


def draw_start(spread: StartSpread, task: Any, episode_seed: int) -> tuple[float, float, float] | None:
    """The local ``(x, y, height)`` (m) episode ``episode_seed`` starts above, or None for the
    task's approach pose. ``(x, y)`` is uniform over the stain placement region of ``task``.
    The draw has its own stream: the stain layout and noise of the episode stay as without it."""
    if not spread.active:
        return None
    rng = np.random.default_rng(np.random.SeedSequence([int(episode_seed), 0x5EED]))
    if rng.random() >= spread.fraction:
        return None
    x0, x1, y0, y1 = task.stains.placement_region(tuple(task.surface.size), getattr(task, "source", ""))
    return float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)), float(rng.uniform(*spread.height))


def start_task(task: Any, start: tuple[float, float, float] | None) -> Any:
    """``task`` with its approach pose moved to ``start`` (local x, y, height; m); ``task`` itself
    when ``start`` is None."""
    if start is None:
        return task
    from scp_wbc.sim.task import ApproachSpec

    moved = copy.copy(task)
    moved.approach = ApproachSpec(height=float(start[2]), xy=(float(start[0]), float(start[1])))
    return moved
