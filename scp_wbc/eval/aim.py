"""Where a failed trial's method was aiming: how close its intents came to the stains it left.

A trial fails with cells still stained. Either the tool went over them without removing them
(force, angle or contact out of band), or it never went there. :func:`intent_gap` tells the two
apart from a run log: the shortest distance, in the surface's (x, y) chart, from a cell left at
the end to any position the policy asked for during the episode (the intents of every segment;
the reference sent to the controller for logs without them). A gap larger than the tool's
footprint means the policy never pointed at what was left. :func:`contact_gap` is the same
distance to where the tool actually touched: a small one means the tool went over (or beside)
the cells in contact without removing them.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def aimed_points(log: Any) -> np.ndarray | None:
    """(N, 3) world positions (m) the method aimed at: the policy's intents of every segment
    (``meta["segments"][i]["intents"]``), else the logged reference ``ref_pos``; None if neither."""
    segs = [s["intents"] for s in log.meta.get("segments") or [] if isinstance(s, dict) and s.get("intents")]
    if segs:
        return np.concatenate([np.asarray(s, float).reshape(-1, 3) for s in segs])
    ref = getattr(log, "ref_pos", None)
    return None if ref is None or len(ref) == 0 else np.asarray(ref, float)


def _gap(cells: Any, pts: np.ndarray, surface: Any) -> float:
    x, y, _ = surface.project(pts)
    aim = np.stack([np.asarray(x, float), np.asarray(y, float)], axis=1)
    c = np.asarray(cells, float).reshape(-1, 2)
    d2 = np.sum((c[:, None, :] - aim[None, :, :]) ** 2, axis=-1)
    return float(np.sqrt(d2.min()))


def intent_gap(log: Any, surface: Any) -> float | None:
    """Shortest distance (m) in ``surface``'s local (x, y) chart from a cell left at the end
    (``meta["cells_left_xy"]``) to a position the method aimed at (:func:`aimed_points`).

    None when no cell was left, or the log records neither the cells left nor where it aimed.
    """
    left = log.meta.get("cells_left_xy")
    if not left:
        return None
    pts = aimed_points(log)
    return None if pts is None else _gap(left, pts, surface)


def contact_gap(log: Any, surface: Any) -> float | None:
    """Shortest distance (m) in ``surface``'s (x, y) chart from a cell left at the end to the
    tool point (``tool_pos``) while it touched the surface (``in_contact``); None when no cell
    was left, the log does not record the cells, or the tool never touched."""
    left = log.meta.get("cells_left_xy")
    touch = np.asarray(getattr(log, "in_contact", []), bool)
    if not left or not touch.any():
        return None
    return _gap(left, np.asarray(log.tool_pos, float)[touch], surface)
