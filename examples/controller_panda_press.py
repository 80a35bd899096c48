"""The whole-body controller on a Franka Panda pressing a sponge on a flat board.

The Panda (robots/panda.yaml) starts above the whiteboard task's surface (IK), moves the sponge
down onto it, then regulates the normal force at a set value while holding its position. Every
quarter second it prints the ground-truth contact force from MuJoCo, the controller's own
estimate (momentum observer on measured joint torques) and the sponge compression.

    .venv/bin/python examples/controller_panda_press.py --force 12 --seconds 3
    .venv/bin/python examples/controller_panda_press.py --viz      # also show it in Meshcat

Swap in your own arm with --robot (a robots/ name, a robot YAML, or a URDF with --ee-frame).
"""

from __future__ import annotations

import argparse
import copy

import numpy as np

from scp_wbc.control import ContactFrame, Reference, WholeBodyController
from scp_wbc.robot import load_robot
from scp_wbc.robot.ik import approach_configuration, surface_tool_pose
from scp_wbc.sim.plant import Plant
from scp_wbc.sim.task import load_task


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="panda")
    parser.add_argument("--ee-frame", default=None)
    parser.add_argument("--task", default="whiteboard")
    parser.add_argument("--force", type=float, default=10.0, help="normal force to hold, N")
    parser.add_argument("--seconds", type=float, default=3.0, help="simulated time, s")
    parser.add_argument("--viz", action="store_true", help="live Meshcat view (prints its URL)")
    args = parser.parse_args()

    robot = load_robot(args.robot, ee_frame=args.ee_frame)
    task = load_task(args.task)
    plant = Plant(robot, task, render_size=None)  # mounts the task's tool on the robot model too
    q0 = approach_configuration(robot, task)
    plant.reset(q0)
    config = copy.deepcopy(task.controller)
    controller = WholeBodyController(robot, config, dt=plant.dt)
    controller.reset(q0)

    surface = plant.surface
    x, y = task.approach.xy
    point = np.asarray(surface.point(x, y), float).reshape(3)
    normal = np.asarray(surface.normal(x, y), float).reshape(3)
    start = robot.frame_pose(q0)
    on_surface = surface_tool_pose(surface, x, y, 0.0)
    on_surface[:3, :3] = start[:3, :3]  # keep the start orientation (tool z = -normal)

    live = None
    if args.viz:
        from scp_wbc.viz.live import LiveView
        from scp_wbc.viz.scene import scene_for_task

        scene = scene_for_task(robot, task, q=q0)
        print(f"Meshcat: {scene.url}")
        live = LiveView(scene, every=40)

    descend, ramp = 1.0, 0.5  # s: move down, then ramp the force up
    n_ticks = int(round(args.seconds / plant.dt))
    tau_meas = plant.measured_torque()
    print(f"{args.robot} on {args.task}: target {args.force:.1f} N")
    print("   t s   phase    F_mujoco N   F_estimate N   compression mm")
    for k in range(n_ticks):
        t = k * plant.dt
        if t < descend:
            s = 0.5 - 0.5 * np.cos(np.pi * t / descend)  # smooth 0 -> 1
            pose = start.copy()
            pose[:3, 3] = (1 - s) * start[:3, 3] + s * on_surface[:3, 3]
            ref, contact, phase = Reference(pose=pose), ContactFrame(point, normal, active=False), "descend"
        else:
            f = args.force * min(1.0, (t - descend) / ramp)
            ref = Reference(pose=on_surface, force_normal=f)
            contact, phase = ContactFrame(point, normal, active=True), "press"
        tau, status = controller.update(plant.q, plant.dq, tau_meas, ref, contact)
        plant.step(tau)
        tau_meas = plant.measured_torque()
        if live is not None:
            live.tick(plant.q, force_origin=plant.tool_pose()[:3, 3], force=controller.estimator.force)
        if k % 250 == 0 or k == n_ticks - 1:
            c = plant.contact()
            est = max(0.0, float(controller.estimator.normal_force(normal)))
            comp = 1e3 * max(0.0, float(np.max(plant.compression()))) if np.size(plant.compression()) else 0.0
            flag = "  (fallback)" if status.fallback else ""
            print(f"{t:6.2f}   {phase:<7}  {c.force_normal:10.2f}   {est:12.2f}   {comp:14.1f}{flag}")
    if live is not None:
        live.close()
    c = plant.contact()
    print(f"final normal force {c.force_normal:.2f} N (target {args.force:.1f} N)")


if __name__ == "__main__":
    main()
