"""Stroke planning on the surface's local (x, y) chart: lanes that cover the remaining stains.

The planner plays a human operator: it groups the stained cells into clusters, and for each
cluster picks a stroke direction (along the trace, or a random one), a lane spacing (the
footprint width divided by a random overlap factor), a speed and whether a lane is wiped back
again. Lanes of a sponge are wiped back and forth without lifting; a squeegee is pulled one
way and lifted between lanes. All coordinates are surface-local (m); the tool's x axis lies
across the stroke (the sponge's long side, the squeegee blade) and the motion is along the
tool's y axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from scp_wbc.config import ConfigError, check_range


@dataclass
class PlannerConfig:
    """Human-like ranges of the scripted operator's strokes (uniform draws, SI units).

    ``speed``: stroke cruise speed m/s; ``overlap``: footprint width / lane spacing;
    ``p_along``: probability to wipe along the trace's main axis (else a random direction);
    ``direction_jitter_deg``: jitter on that axis; ``p_repeat``: probability that a lane is wiped a
    second time (back over it); ``lead``: run-in/run-out beyond the stain along the stroke, m;
    ``lift_height``: tool height above the surface between strokes, m; ``cluster_gap``: stains
    closer than this are wiped as one cluster, m; ``edge_margin``: the tool centre keeps this far
    from the surface border, m; ``touch_time``/``release_time``: force ramp durations, s;
    ``ramp_time``: speed ramp at both ends of a move, s; ``free_speed``: speed in the air, m/s.
    """

    speed: tuple[float, float] = (0.08, 0.18)
    overlap: tuple[float, float] = (1.2, 1.8)
    p_along: float = 0.6
    direction_jitter_deg: float = 15.0
    p_repeat: float = 0.2
    lead: tuple[float, float] = (0.01, 0.03)
    lift_height: tuple[float, float] = (0.02, 0.04)
    cluster_gap: float = 0.05
    edge_margin: float = 0.02
    touch_time: float = 0.5
    release_time: float = 0.25
    ramp_time: float = 0.25
    free_speed: float = 0.25

    def validate(self, source: str) -> None:
        for key in ("speed", "overlap", "lead", "lift_height"):
            lo, hi = getattr(self, key)
            if not (0 < lo <= hi):
                raise ConfigError(f"{source}: key 'planner.{key}': expected 0 < min <= max, got {(lo, hi)}")
        if self.overlap[0] < 1.0:
            raise ConfigError(f"{source}: key 'planner.overlap': lanes must overlap (>= 1), got {self.overlap}")
        check_range(source, "planner.p_along", self.p_along, 0.0, 1.0)
        check_range(source, "planner.p_repeat", self.p_repeat, 0.0, 1.0)
        check_range(source, "planner.cluster_gap", self.cluster_gap, 0.0, 1.0)
        check_range(source, "planner.touch_time", self.touch_time, 0.05, 5.0)
        check_range(source, "planner.release_time", self.release_time, 0.02, 5.0)
        check_range(source, "planner.ramp_time", self.ramp_time, 0.02, 5.0)
        check_range(source, "planner.free_speed", self.free_speed, 0.01, 2.0)


@dataclass
class Lane:
    """One straight pass: from ``start`` to ``end`` (local x, y, m) at ``speed`` m/s."""

    start: np.ndarray
    end: np.ndarray
    speed: float


@dataclass
class ClusterPlan:
    """Lanes over one stain cluster, wiped in order with a fixed tool yaw.

    ``yaw``: tool rotation about the inward normal relative to the surface chart (rad, see
    :func:`stroke_yaw`); ``lift_between``: lift off between lanes (squeegee) instead of
    sliding to the next lane in contact; ``direction``: unit stroke direction (local).
    """

    lanes: list[Lane]
    yaw: float
    direction: np.ndarray
    lift_between: bool
    lift_height: float
    spacing: float
    overlap: float


@dataclass
class StrokePlan:
    """Clusters in the order they are wiped."""

    clusters: list[ClusterPlan] = field(default_factory=list)

    @property
    def n_lanes(self) -> int:
        return sum(len(c.lanes) for c in self.clusters)


def stroke_yaw(direction: np.ndarray, flip: bool = False) -> float:
    """Tool yaw (rad) whose y axis points along the local stroke ``direction`` (x, y).

    With the base tool rotation ``F diag(1, -1, -1)`` (F the surface frame (t_x, t_y, n)), a yaw
    ``psi`` about the tool z axis puts the tool y axis at local ``(-sin psi, -cos psi)``;
    ``flip`` returns the yaw of the opposite y axis (tool turned by pi about the normal).
    """
    th = float(np.arctan2(direction[1], direction[0]))
    psi = -th - np.pi / 2 + (np.pi if flip else 0.0)
    return float(np.arctan2(np.sin(psi), np.cos(psi)))


def _wrap(a: float) -> float:
    return float(np.arctan2(np.sin(a), np.cos(a)))


def cluster_cells(dirty: np.ndarray, cell_size: float, gap: float) -> list[np.ndarray]:
    """Indices ``(k, 2)`` of dirty cells per cluster (cells closer than ``gap`` m join)."""
    r = max(0, int(np.ceil(gap / cell_size / 2)))
    grown = ndimage.binary_dilation(dirty, iterations=r) if r else dirty
    labels, n = ndimage.label(grown, structure=np.ones((3, 3), bool))
    out = []
    for k in range(1, n + 1):
        idx = np.argwhere((labels == k) & dirty)
        if len(idx):
            out.append(idx)
    return out


def plan_strokes(dirty: np.ndarray, xs: np.ndarray, ys: np.ndarray, cell_size: float,
                 surface_size: tuple[float, float], footprint_half: tuple[float, float],
                 tool_type: str, start_xy: np.ndarray, comfort_yaw: float,
                 config: PlannerConfig, rng: np.random.Generator) -> StrokePlan:
    """Plan lanes that cover every dirty cell.

    Args:
        dirty: (nx, ny) stained cells; ``xs``, ``ys`` their centre coordinates (local, m).
        cell_size: cell side, m.
        surface_size: (a, b) of the surface rectangle, m.
        footprint_half: tool footprint half extents (along tool x = across the stroke, along
            tool y = along the stroke), m.
        tool_type: ``"sponge"`` (back and forth) or ``"squeegee"`` (one way, lift between lanes).
        start_xy: current tool position on the chart (local x, y), m; the nearest cluster is first.
        comfort_yaw: preferred tool yaw (rad); of the two yaws of a stroke direction the closer is used.
        config: ranges of the human-like choices; rng: random source.
    """
    clusters = cluster_cells(dirty, cell_size, config.cluster_gap)
    a, b = surface_size
    hx, hy = footprint_half
    width = 2 * hx
    lim = np.array([a / 2 - config.edge_margin, b / 2 - config.edge_margin])
    pts_all = [np.stack([xs[c[:, 0]], ys[c[:, 1]]], axis=1) for c in clusters]
    order: list[int] = []
    pos = np.asarray(start_xy, float)[:2]
    remaining = list(range(len(pts_all)))
    while remaining:
        d = [np.min(np.linalg.norm(pts_all[i] - pos, axis=1)) for i in remaining]
        k = remaining.pop(int(np.argmin(d)))
        order.append(k)
        pos = pts_all[k].mean(axis=0)
    plan = StrokePlan()
    pos = np.asarray(start_xy, float)[:2]
    for k in order:
        P = pts_all[k]
        c = P.mean(axis=0)
        if rng.random() < config.p_along and len(P) >= 3:
            cov = np.cov((P - c).T)
            w, V = np.linalg.eigh(cov)
            axis = V[:, int(np.argmax(w))]
            th = np.arctan2(axis[1], axis[0]) + np.deg2rad(rng.uniform(-1, 1) * config.direction_jitter_deg)
        else:
            th = rng.uniform(0, np.pi)
        d = np.array([np.cos(th), np.sin(th)])
        e = np.array([-d[1], d[0]])
        s, r = (P - c) @ d, (P - c) @ e
        half_cell = cell_size / 2
        r0, r1 = r.min() - half_cell, r.max() + half_cell
        overlap = float(rng.uniform(*config.overlap))
        spacing = width / overlap
        span = r1 - r0
        # lanes whose footprints cover [r0, r1], centred on the cluster's cross extent
        n_lanes = max(1, int(np.ceil(max(0.0, span - width) / spacing - 1e-9)) + 1)
        offsets = (r0 + r1) / 2 + (np.arange(n_lanes) - (n_lanes - 1) / 2) * spacing
        lead = float(rng.uniform(*config.lead))
        s0, s1 = s.min() - half_cell - hy - lead, s.max() + half_cell + hy + lead
        speed = float(rng.uniform(*config.speed))
        # start on the side nearest to the current position
        cand = [c + offsets[0] * e + s0 * d, c + offsets[0] * e + s1 * d,
                c + offsets[-1] * e + s0 * d, c + offsets[-1] * e + s1 * d]
        j = int(np.argmin([np.linalg.norm(p - pos) for p in cand]))
        if j >= 2:
            offsets = offsets[::-1]
        forward = j % 2 == 0
        lanes: list[Lane] = []
        squeegee = tool_type == "squeegee"
        for i, o in enumerate(offsets):
            a_pt, b_pt = c + o * e + s0 * d, c + o * e + s1 * d
            if squeegee:
                p0, p1 = (a_pt, b_pt) if forward else (b_pt, a_pt)
            else:
                p0, p1 = (a_pt, b_pt) if forward == (i % 2 == 0) else (b_pt, a_pt)
            p0, p1 = np.clip(p0, -lim, lim), np.clip(p1, -lim, lim)
            v = speed * float(rng.uniform(0.9, 1.1))
            lanes.append(Lane(p0, p1, v))
            if rng.random() < config.p_repeat:
                if squeegee:
                    lanes.append(Lane(p0.copy(), p1.copy(), v))
                else:
                    lanes.append(Lane(p1.copy(), p0.copy(), v))
                    lanes.append(Lane(p0.copy(), p1.copy(), v))
        # sponge back-and-forth: lanes must alternate; a repeated lane adds a back and forth pair
        direction = d if forward else -d
        yaws = [stroke_yaw(direction), stroke_yaw(direction, flip=True)]
        yaw = min(yaws, key=lambda y: abs(_wrap(y - comfort_yaw)))
        plan.clusters.append(ClusterPlan(lanes, yaw, direction, squeegee,
                                         float(rng.uniform(*config.lift_height)), spacing, overlap))
        pos = lanes[-1].end
    return plan
