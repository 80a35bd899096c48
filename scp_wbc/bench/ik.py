"""Pose IK: placo (KinematicsSolver) against mink on the MuJoCo model, same targets and starts."""

from __future__ import annotations

import argparse
import time

import numpy as np

from scp_wbc.bench import figure, median

NAME = "ik"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="iiwa14", help="robot name, YAML or URDF (default iiwa14)")
    parser.add_argument("--targets", type=int, default=30, help="random reachable targets (default 30)")
    parser.add_argument("--seed", type=int, default=0)


def run(args: argparse.Namespace) -> list[dict]:
    from scp_wbc.robot import load_robot
    from scp_wbc.robot.ik import MinkPoseIK, PoseIK

    robot = load_robot(getattr(args, "robot", "iiwa14"))
    offset = np.eye(4)
    offset[2, 3] = 0.1
    robot.set_tool(offset)
    rng = np.random.default_rng(getattr(args, "seed", 0))
    n = int(getattr(args, "targets", 30))
    targets = []
    for _ in range(n):
        q = np.clip(robot.q_home + rng.uniform(-0.6, 0.6, robot.n), robot.q_min + 0.05, robot.q_max - 0.05)
        targets.append(robot.frame_pose(q))
    placo_ik, mink_ik = PoseIK(robot), MinkPoseIK(robot)
    out = []
    for label, solver in (("placo", placo_ik), ("mink", mink_ik)):
        solver.solve(targets[0], robot.q_home)  # warm-up
        times, iters, ok = [], [], 0
        for T in targets:
            t0 = time.perf_counter()
            res = solver.solve(T, robot.q_home)
            times.append(time.perf_counter() - t0)
            iters.append(res.iterations)
            ok += res.success
        t_med = median(times) * 1e3
        out.append(figure(NAME, f"{label}_solve_median", t_med, "ms", robot=robot.name, targets=n))
        out.append(figure(NAME, f"{label}_iter_median", t_med * 1e3 / max(1.0, median(iters)), "us",
                          robot=robot.name, iterations=median(iters)))
        out.append(figure(NAME, f"{label}_success", ok / n, "fraction", robot=robot.name))
    out.append(figure(NAME, "ratio", out[3]["value"] / out[0]["value"], "mink/placo solve time", robot=robot.name))
    return out
