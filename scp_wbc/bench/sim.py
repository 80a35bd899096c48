"""MuJoCo plant: median step time with the tool pressed on the surface, time per camera frame."""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="iiwa14", help="robot name or YAML path")
    parser.add_argument("--task", default="all",
                        help="task name or YAML path; 'all': whiteboard, freeform and windscreen")
    parser.add_argument("--steps", type=int, default=2000, help="timed physics steps")
    parser.add_argument("--frames", type=int, default=50, help="timed frames per camera")
    parser.add_argument("--size", type=int, nargs=2, default=None, metavar=("H", "W"),
                        help="image size (default: the task's cameras.size)")


def run(args: argparse.Namespace) -> list[dict]:
    tasks = ["whiteboard", "freeform", "windscreen"] if args.task == "all" else [args.task]
    figs: list[dict] = []
    for task in tasks:
        figs += _run_task(args, task)
    return figs


def _run_task(args: argparse.Namespace, task_name: str) -> list[dict]:
    """Figures for one task: the tool is pressed onto the surface centre with the task's
    reference force by :func:`scp_wbc.sim.contact.press_torque`, then ``mj_step`` is timed."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from scp_wbc.bench import figure, median, percentile
    from scp_wbc.robot import load_robot
    from scp_wbc.robot.ik import solve_pose_ik, surface_tool_pose
    from scp_wbc.sim.contact import press_torque
    from scp_wbc.sim.plant import Plant
    from scp_wbc.sim.task import load_task

    robot = load_robot(args.robot)
    task = load_task(task_name)
    size = tuple(args.size) if args.size else tuple(task.cameras.size)
    plant = Plant(robot, task, render_size=size)
    target = surface_tool_pose(plant.surface, 0.0, 0.0, 0.005)
    res = solve_pose_ik(robot, target, robot.q_home)
    plant.reset(res.q)
    force = task.contact.force_ref
    for _ in range(1500):  # settle into contact
        plant.step(press_torque(robot, plant.q, plant.dq, target, force))
    m, d = plant.model, plant.data
    tau = press_torque(robot, plant.q, plant.dq, target, force)
    plant.step(tau)
    times = []
    ncon = []
    for i in range(args.steps):
        if i % 10 == 0:  # keep the press closed-loop, outside the timed region
            tau = press_torque(robot, plant.q, plant.dq, target, force)
            d.ctrl[plant._act] = tau
        t0 = time.perf_counter()
        mujoco.mj_step(m, d)
        times.append(time.perf_counter() - t0)
        ncon.append(d.ncon)
    contact = plant.contact()
    common = dict(robot=robot.name, task=task.name, tool=task.tool.type)
    figs = [
        figure("sim", "step_median", median(times) * 1e6, "us", contacts=int(np.median(ncon)),
               force_normal=round(contact.force_normal, 2), in_contact=contact.in_contact, **common),
        figure("sim", "step_p95", percentile(times, 95) * 1e6, "us", **common),
    ]
    t_all = []
    for cam in plant.camera_names:
        plant.render(cam)
        for _ in range(args.frames):
            t0 = time.perf_counter()
            plant.render(cam)
            t_all.append(time.perf_counter() - t0)
    figs.append(figure("sim", "render_median", median(t_all) * 1e3, "ms", size=f"{size[0]}x{size[1]}",
                       cameras=len(plant.camera_names), **common))
    plant.close()
    return figs
