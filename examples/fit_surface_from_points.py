"""Fit the paper's surface encoding (uv frame + Gaussian-kernel height function) to a point cloud.

The point cloud is sampled, with noise, from a task's ground-truth surface (default: the
free-form surface with bumps and saddles); replace ``points`` with your own scan (N x 3, metres,
world frame) or load it from a file with --points (a .npy or whitespace-separated .txt/.xyz).
The script prints how well the fitted surface matches the ground truth on held-out points,
projects a point hovering above the surface, and saves the model (.npz) for later use.

    .venv/bin/python examples/fit_surface_from_points.py --task freeform --n 1500 --noise 0.001
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from scp_wbc.sim.task import load_task
from scp_wbc.surface import SurfaceConfig, SurfaceModel


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="freeform", help="task whose surface is sampled")
    parser.add_argument("--points", type=Path, default=None, help="your own point cloud (.npy or text, N x 3)")
    parser.add_argument("--n", type=int, default=1500, help="points sampled from the task surface")
    parser.add_argument("--noise", type=float, default=0.001, help="noise std along the normal, m")
    parser.add_argument("--grid", type=int, default=14, help="kernels per side")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("surface_model.npz"))
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    truth = load_task(args.task).make_surface()
    if args.points is not None:
        points = np.load(args.points) if args.points.suffix == ".npy" else np.loadtxt(args.points)
        normal_hint = None
    else:
        points, normals = truth.sample(args.n, rng, margin=0.01)
        points = points + args.noise * rng.standard_normal((len(points), 1)) * normals
        normal_hint = normals.mean(axis=0)  # which side is free (towards the robot)

    model = SurfaceModel.fit(points, config=SurfaceConfig(grid=(args.grid, args.grid)), normal_hint=normal_hint)
    print(f"fitted {len(points)} points with a {args.grid}x{args.grid} kernel grid")

    if args.points is None:
        test, test_n = truth.sample(400, np.random.default_rng(args.seed + 1), margin=0.03)
        proj = model.project(test)
        err = np.abs(proj.distance)
        ang = np.degrees(np.arccos(np.clip(np.sum(proj.normal * test_n, axis=-1), -1.0, 1.0)))
        print(f"held-out points: distance to the fit median {1e3 * np.median(err):.2f} mm, "
              f"max {1e3 * err.max():.2f} mm; normal error median {np.median(ang):.2f} deg, max {ang.max():.2f} deg")

    hover = points[len(points) // 2] + 0.05 * model.normal(model.to_uv(points[len(points) // 2]))
    p = model.project(hover)
    print(f"a point 5 cm above the surface projects to {np.round(p.point, 4).tolist()} m, "
          f"signed distance {1e3 * float(p.distance):.1f} mm, normal {np.round(p.normal, 3).tolist()}, "
          f"in domain: {bool(p.in_domain)}")
    model.save(args.out)
    again = SurfaceModel.load(args.out)
    assert np.allclose(again.point(p.uv), p.point)
    print(f"saved to {args.out}")


if __name__ == "__main__":
    main()
