"""The local (u, v) reference frame of a demonstrated surface, eq. (uvparam).

``(u, v) = (e_x^T (p - o) / s_x, e_y^T (p - o) / s_y)``: ``e_x``, ``e_y`` are the first two
principal axes of the demonstrated contact points, ``e_z = e_x x e_y`` their normal (oriented
towards the free side), ``o`` the centre of the points' bounding box in the PCA plane (at the
points' mean height) and ``s_x``, ``s_y`` half the extents, so that the demonstrated region
maps to ``[-1, 1]^2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class SurfaceFitError(ValueError):
    """Demonstration data cannot define a surface (too few, collinear or non-finite points)."""


@dataclass
class SurfaceFrame:
    """Origin ``o`` (3,) m, axes (3, 3) with columns ``e_x, e_y, e_z`` (world), scales (2,) m."""

    origin: np.ndarray
    axes: np.ndarray
    scale: np.ndarray

    def to_uvh(self, p: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> (u, v, h): eq. (uvparam) plus the height ``e_z^T (p - o)`` (m)."""
        loc = (np.asarray(p, float) - self.origin) @ self.axes
        return np.concatenate([loc[..., :2] / self.scale, loc[..., 2:]], axis=-1)

    def to_uv(self, p: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> (u, v) (..., 2), eq. (uvparam)."""
        return self.to_uvh(p)[..., :2]

    def to_world(self, u: np.ndarray, v: np.ndarray, h: np.ndarray) -> np.ndarray:
        """``o + s_x u e_x + s_y v e_y + h e_z`` (..., 3), world m."""
        u, v, h = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float), np.asarray(h, float))
        loc = np.stack([u * self.scale[0], v * self.scale[1], h], axis=-1)
        return self.origin + loc @ self.axes.T


def fit_frame(points: np.ndarray, normal_hint: np.ndarray | None = None,
              min_aspect: float = 1e-3) -> SurfaceFrame:
    """PCA frame of contact points ``(M, 3)`` (world, m).

    ``e_z`` is flipped to agree with ``normal_hint`` (a free-side direction, world); without a
    hint it is given a non-negative world z component. ``e_x`` is signed so that its largest
    component is positive (a deterministic frame for the same data); ``e_y = e_z x e_x``.

    Raises:
        SurfaceFitError: fewer than 3 points, NaN/inf, or points (nearly) collinear: second
            principal extent below ``min_aspect`` times the first.
    """
    p = np.asarray(points, float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise SurfaceFitError(f"demonstration points: expected shape (M, 3), got {p.shape}")
    if p.shape[0] < 3:
        raise SurfaceFitError(f"demonstration points: need at least 3 points, got {p.shape[0]}")
    if not np.all(np.isfinite(p)):
        raise SurfaceFitError("demonstration points contain NaN or inf")
    mean = p.mean(axis=0)
    _, sv, vt = np.linalg.svd(p - mean, full_matrices=False)
    if sv[0] <= 0 or sv[1] < min_aspect * sv[0]:
        raise SurfaceFitError(
            f"demonstration points are (nearly) collinear or coincident (principal extents {sv[0]:.3g}, "
            f"{sv[1]:.3g}): cannot define a surface frame")
    ex, ez = vt[0], np.cross(vt[0], vt[1])
    hint = np.array([0.0, 0.0, 1.0]) if normal_hint is None else np.asarray(normal_hint, float)
    if hint.shape != (3,) or not np.all(np.isfinite(hint)) or np.linalg.norm(hint) == 0:
        raise SurfaceFitError(f"normal_hint: expected a finite non-zero 3-vector, got {normal_hint!r}")
    if np.dot(ez, hint) < 0:
        ez = -ez
    if ex[np.argmax(np.abs(ex))] < 0:
        ex = -ex
    ez /= np.linalg.norm(ez)
    ex /= np.linalg.norm(ex)
    ey = np.cross(ez, ex)
    axes = np.stack([ex, ey, ez], axis=1)
    loc = (p - mean) @ axes
    lo, hi = loc[:, :2].min(axis=0), loc[:, :2].max(axis=0)
    centre = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.0])
    origin = mean + axes @ centre
    scale = (hi - lo) / 2.0
    return SurfaceFrame(origin=origin, axes=axes, scale=scale)
