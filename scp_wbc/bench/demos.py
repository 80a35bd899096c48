"""Demonstration generation: demonstrations per minute and dataset size per episode."""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from scp_wbc.bench import figure


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", default="whiteboard", help="task name or YAML (default whiteboard)")
    parser.add_argument("--robot", default="iiwa14", help="robot name or YAML (default iiwa14)")
    parser.add_argument("--episodes", type=int, default=2, help="episodes to record (default 2)")
    parser.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    parser.add_argument("--workers", type=int, default=1,
                        help="recording processes (default 1; demos_per_minute then counts them all)")


def _dir_size(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def run(args: argparse.Namespace) -> list[dict]:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from scp_wbc.expert.demos import generate_demos
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.task import load_task

    task = load_task(getattr(args, "task", "whiteboard"))
    robot = load_robot(getattr(args, "robot", "iiwa14"))
    n = int(getattr(args, "episodes", 2))
    workers = int(getattr(args, "workers", 1))
    sim_time = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "demos.zarr"
        t0 = time.perf_counter()
        rep = generate_demos(task, robot, n, int(getattr(args, "seed", 0)), out, keep_failed=True,
                             on_episode=lambda m: sim_time.append(m["duration"]), workers=workers)
        wall = time.perf_counter() - t0
        size = _dir_size(out)
    extra = {"task": task.name, "robot": robot.name, "episodes": rep.episodes, "workers": workers}
    sim = sum(sim_time)
    return [
        figure("demos", "demos_per_minute", 60.0 * rep.attempts / wall, "1/min", **extra),
        figure("demos", "dataset_mb_per_episode", size / 1e6 / max(rep.episodes, 1), "MB", **extra),
        figure("demos", "sim_seconds_per_episode", sim / max(len(sim_time), 1), "s", **extra),
        figure("demos", "realtime_factor", sim / wall if wall > 0 else 0.0, "x", **extra),
    ]
