"""Similarity mapping: time to map one 16-point intent segment onto a fitted surface."""

from __future__ import annotations

import argparse
import os

import numpy as np

from scp_wbc.bench import figure, median, percentile, time_calls_cpu


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeats", type=int, default=200, help="timed calls per figure")
    parser.add_argument("--seed", type=int, default=0)


def _setup(seed: int):
    from scp_wbc import quaternion as Q
    from scp_wbc.sim.surfaces import BumpsSurface, pose_matrix
    from scp_wbc.surface import SurfaceModel

    truth = BumpsSurface((0.5, 0.4), pose_matrix((0.6, 0.0, 0.3), (0.0, 0.0, 0.0)))
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.25, 0.25, 2000)
    y = rng.uniform(-0.2, 0.2, 2000)
    F = truth.frame(x, y)
    quats = Q.quat_from_matrix(np.stack([F[..., 0], -F[..., 1], -F[..., 2]], axis=-1))
    points = truth.point(x, y) + rng.normal(scale=5e-4, size=(2000, 3))
    model = SurfaceModel.fit(points, quats)
    segments = []
    for _ in range(16):
        th = rng.uniform(0, np.pi)
        t = np.linspace(-0.08, 0.08, 16)
        cx, cy = rng.uniform(-0.1, 0.1, 2)
        xs, ys = cx + t * np.cos(th), cy + t * np.sin(th)
        segments.append(truth.point(xs, ys) + rng.uniform(0.005, 0.02, (16, 1)) * truth.normal(xs, ys))
    return model, segments


def run(args: argparse.Namespace) -> list[dict]:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from scp_wbc.mapping import MappingConfig, SimilarityMapper

    repeats = getattr(args, "repeats", 200)
    model, segments = _setup(getattr(args, "seed", 0))
    figs = []
    for name, cfg in (("map_segment", MappingConfig()), ("project_segment", MappingConfig(lam=0.0))):
        mapper = SimilarityMapper(model, cfg)
        k = [0]

        def call():
            mapper.map(segments[k[0] % len(segments)])
            k[0] += 1

        ts, cpu = time_calls_cpu(call, repeats)
        iters = [mapper.map(s).iterations for s in segments]
        figs.append(figure("mapping", f"{name}_median", median(ts) * 1e6, "us", points=16, lam=cfg.lam,
                           kernels=int(np.prod(model.config.grid)), lbfgs_iterations_median=float(np.median(iters)),
                           cpu_us=round(median(cpu) * 1e6, 1)))
        figs.append(figure("mapping", f"{name}_p90", percentile(ts, 90) * 1e6, "us", points=16, lam=cfg.lam))
    return figs
