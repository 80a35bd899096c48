"""Orientation prior at a surface point: eq. (weighted_orientation).

For a target point ``p_D`` the K nearest demonstration points ``p_i`` (KD-tree,
:class:`scipy.spatial.cKDTree`) vote with weights ``(d - ||p_D - p_i||) / d``; the prior is the
weighted Karcher mean of their orientations ``q_i`` (:func:`scp_wbc.quaternion.karcher_mean`,
Gauss-Newton on S^3 to 1e-10 rad). Neighbours farther than ``d`` get weight 0; if none is within
``d`` the nearest neighbour's orientation is returned (and reported by ``weights``).
``d = None`` picks, per query, ``1.5 x`` the distance of its K-th neighbour, so all K weights lie
in ``[1/3, 1]``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from scp_wbc import quaternion as Q


class OrientationPrior:
    """Distance-weighted intrinsic mean of the K nearest demonstration orientations."""

    def __init__(self, points: np.ndarray, quats: np.ndarray, k: int = 8, d: float | None = None):
        """``points`` (M, 3) world m, ``quats`` (M, 4) (w, x, y, z), normalised here."""
        self.points = np.asarray(points, float)
        self.quats = Q.normalize(quats)
        if len(self.points) != len(self.quats):
            raise ValueError(f"orientation prior: {len(self.points)} points but {len(self.quats)} quaternions")
        self.k = int(min(k, len(self.points)))
        self.d = d
        self.tree = cKDTree(self.points)

    def weights(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Neighbour indices (..., K) and weights (..., K) of eq. (weighted_orientation)."""
        p = np.asarray(p, float)
        dist, idx = self.tree.query(p, k=self.k)
        if self.k == 1:
            dist, idx = dist[..., None], idx[..., None]
        d = 1.5 * np.maximum(dist[..., -1:], 1e-9) if self.d is None else self.d
        w = np.clip((d - dist) / d, 0.0, None)
        none = w.sum(axis=-1) <= 0
        if np.any(none):
            w = np.where(none[..., None], np.eye(self.k)[0], w)
        return idx, w

    def __call__(self, p: np.ndarray) -> np.ndarray:
        """Prior orientation(s) (..., 4) at world point(s) ``p`` (..., 3)."""
        idx, w = self.weights(p)
        q = self.quats[idx]  # (..., K, 4)
        return Q.karcher_mean(q, w)
