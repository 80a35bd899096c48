"""Shared fixtures for the geometry tests: single-threaded numerics and ground-truth surfaces
from :mod:`scp_wbc.sim.surfaces` with demonstration data sampled from them."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pytest

from scp_wbc import quaternion as Q
from scp_wbc.sim.surfaces import (BumpsSurface, MeshSurface, PlaneSurface, Surface, WindscreenSurface,
                                  pose_matrix)

POSE = pose_matrix((0.6, 0.1, 0.3), (10.0, -15.0, 30.0))


def make_truth(kind: str) -> Surface:
    """Task-like ground-truth surfaces placed at a tilted world pose."""
    if kind == "plane":
        return PlaneSurface((0.6, 0.4), POSE)
    if kind == "bumps":
        return BumpsSurface((0.5, 0.4), POSE)
    if kind == "windscreen":
        return WindscreenSurface((0.8, 0.6), POSE)
    if kind == "mesh":
        v, f = WindscreenSurface((0.6, 0.5), np.eye(4)).mesh(0.01)
        return MeshSurface(v, f, pose=POSE)
    raise KeyError(kind)


def tool_quats(surface: Surface, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Tool orientation in contact (tool z = -n, tool x = surface t_x), (w, x, y, z)."""
    F = surface.frame(x, y)
    R = np.stack([F[..., 0], -F[..., 1], -F[..., 2]], axis=-1)
    return Q.quat_from_matrix(R)


def demo_data(surface: Surface, n: int = 2000, noise: float = 5e-4, seed: int = 0, margin: float = 0.0):
    """Noisy contact points (isotropic ``noise`` m per axis) and their tool orientations."""
    rng = np.random.default_rng(seed)
    a, b = surface.size
    x = rng.uniform(-a / 2 + margin, a / 2 - margin, n)
    y = rng.uniform(-b / 2 + margin, b / 2 - margin, n)
    p = surface.point(x, y) + rng.normal(scale=noise, size=(n, 3))
    return p, tool_quats(surface, x, y)


@pytest.fixture(scope="session")
def fitted():
    """Cache of (truth, SurfaceModel) per surface kind (fit once per session)."""
    from scp_wbc.surface import SurfaceModel

    cache: dict[str, tuple[Surface, SurfaceModel]] = {}

    def get(kind: str):
        if kind not in cache:
            truth = make_truth(kind)
            p, q = demo_data(truth)
            cache[kind] = (truth, SurfaceModel.fit(p, q))
        return cache[kind]

    return get
