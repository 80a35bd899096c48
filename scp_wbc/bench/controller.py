"""Per-tick time of the whole-body controller, beside mink's IK iteration and placo's DynamicsSolver.

All three run in this process on the same robot URDF and the same moving tool target. Our tick
is ``WholeBodyController.update`` (pinocchio update, observer, tasks, limits, QP, output) in the
full contact configuration (frame, normal-alignment, force, posture and damping tasks; position,
velocity and torque limits, and the surface approach limit's check; ``tick_no_approach_limit``
without that check); the state comes from integrating the rigid-body dynamics (ABA) with
the returned torques, outside the timed region. mink: one ``solve_ik`` call (velocity IK with a
FrameTask, configuration and velocity limits) plus integration, on ``mink.Configuration`` of the
MuJoCo model of the URDF. placo: one ``DynamicsSolver.solve(True)`` with a frame task, a joints
posture task, torque, velocity and joint limits.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pinocchio as pin

from scp_wbc.bench import figure, median, percentile

BENCH = "controller"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="iiwa14", help="robot name or YAML (default iiwa14)")
    parser.add_argument("--ticks", type=int, default=3000, help="timed ticks per solver (default 3000)")
    parser.add_argument("--backend", default="proxsuite", help="QP backend of our controller")


def _target(T0: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """A moving tool target (4x4, world) and its twist, around ``T0``."""
    T = T0.copy()
    w = 2.0
    T[:3, 3] += [0.05 * np.sin(w * t), 0.08 * np.sin(0.7 * w * t), 0.0]
    twist = np.zeros(6)
    twist[:3] = [0.05 * w * np.cos(w * t), 0.08 * 0.7 * w * np.cos(0.7 * w * t), 0.0]
    return T, twist


def _ours(robot, ticks: int, backend: str, contact: bool,
          approach: bool = True) -> tuple[list[float], dict[str, list[float]]]:
    from scp_wbc.control import ContactFrame, ControllerConfig, Reference, WholeBodyController

    cfg = ControllerConfig()
    cfg.approach_limit.active = approach
    ctrl = WholeBodyController(robot, cfg, dt=1e-3, backend=backend)
    ctrl.reset(robot.q_home)
    model, data = robot.model, robot.model.createData()
    q, dq = robot.q_home.copy(), np.zeros(robot.n)
    T0 = robot.frame_pose(q)
    normal = -T0[:3, 2]
    times: list[float] = []
    stages: dict[str, list[float]] = {}
    tau = np.zeros(robot.n)
    for k in range(ticks + 200):
        T, twist = _target(T0, k * 1e-3)
        cf = ContactFrame(point=T[:3, 3], normal=normal, active=True) if contact else None
        ref = Reference(pose=T, twist=twist, force_normal=10.0)
        t0 = time.perf_counter()
        tau, status = ctrl.update(q, dq, tau, ref, cf)
        dt = time.perf_counter() - t0
        if k >= 200:
            times.append(dt)
            for name, v in status.stage_times.items():
                stages.setdefault(name, []).append(v)
        # the surface pushes back what the force task presses (a static contact model)
        tau_ext = robot.frame_jacobian(q)[:3].T @ normal * status.force_command if contact else 0.0
        ddq = pin.aba(model, data, q, dq, tau - robot.damping * dq + tau_ext)
        dq = dq + 1e-3 * ddq
        q = pin.integrate(model, q, 1e-3 * dq)
    return times, stages


def _mink(robot, ticks: int) -> list[float]:
    import mink
    import mujoco

    mj = mujoco.MjModel.from_xml_path(str(robot.urdf_path))
    cfg = mink.Configuration(mj)
    cfg.update(robot.q_home.copy())
    body = mj.body(mj.nbody - 1).name
    task = mink.FrameTask(body, "body", position_cost=1.0, orientation_cost=0.5, lm_damping=1e-6)
    limits = [mink.ConfigurationLimit(mj), mink.VelocityLimit(mj, {mj.joint(i).name: float(robot.v_max[i])
                                                                  for i in range(mj.njnt)})]
    T0 = cfg.get_transform_frame_to_world(body, "body").as_matrix()
    times = []
    for k in range(ticks + 50):
        T, _ = _target(T0, k * 1e-3)
        task.set_target(mink.SE3.from_matrix(T))
        t0 = time.perf_counter()
        v = mink.solve_ik(cfg, [task], 1e-3, "daqp", damping=1e-6, limits=limits)
        cfg.integrate_inplace(v, 1e-3)
        dt = time.perf_counter() - t0
        if k >= 50:
            times.append(dt)
    return times


def _placo(robot, ticks: int) -> list[float]:
    import placo

    w = placo.RobotWrapper(str(robot.urdf_path), placo.Flags.ignore_collisions)
    for j, name in enumerate(robot.joint_names):
        w.set_joint(name, float(robot.q_home[j]))
    w.update_kinematics()
    solver = placo.DynamicsSolver(w)
    solver.mask_fbase(True)
    solver.dt = 1e-3
    solver.enable_torque_limits(True)
    solver.enable_velocity_limits(True)
    solver.enable_joint_limits(True)
    T0 = w.get_T_world_frame(robot.flange_frame)
    task = solver.add_frame_task(robot.flange_frame, T0)
    task.configure("tool", "soft", 1.0, 0.5)
    posture = solver.add_joints_task()
    posture.set_joints({name: float(robot.q_home[j]) for j, name in enumerate(robot.joint_names)})
    posture.configure("posture", "soft", 1e-3)
    times = []
    for k in range(ticks + 50):
        T, _ = _target(T0, k * 1e-3)
        task.T_world_frame = T
        t0 = time.perf_counter()
        w.update_kinematics()
        solver.solve(True)
        dt = time.perf_counter() - t0
        if k >= 50:
            times.append(dt)
    return times


def run(args: argparse.Namespace) -> list[dict]:
    """Figures in microseconds (median and p99 over ``--ticks`` ticks)."""
    from scp_wbc.robot import load_robot

    robot_name = getattr(args, "robot", "iiwa14")
    ticks = int(getattr(args, "ticks", 3000))
    backend = getattr(args, "backend", "proxsuite")
    robot = load_robot(robot_name)
    offset = np.eye(4)
    offset[2, 3] = 0.09
    robot.set_tool(offset, mass=0.28)
    extra = {"robot": robot.name, "ticks": ticks}
    us = 1e6
    times, stages = _ours(robot, ticks, backend, contact=True)
    free, _ = _ours(robot, ticks, backend, contact=False)
    no_approach, _ = _ours(robot, ticks, backend, contact=True, approach=False)
    out = [figure(BENCH, "tick_median", median(times) * us, "us", backend=backend, **extra),
           figure(BENCH, "tick_p99", percentile(times, 99) * us, "us", backend=backend, **extra),
           figure(BENCH, "tick_no_approach_limit_median", median(no_approach) * us, "us", backend=backend, **extra),
           figure(BENCH, "tick_free_space_median", median(free) * us, "us", backend=backend, **extra)]
    for name, v in stages.items():
        out.append(figure(BENCH, f"stage_{name}_median", median(v) * us, "us", **extra))
    mink_t = _mink(robot, ticks)
    out.append(figure(BENCH, "mink_iter_median", median(mink_t) * us, "us", **extra))
    placo_t = _placo(robot, ticks)
    out.append(figure(BENCH, "placo_tick_median", median(placo_t) * us, "us", **extra))
    out.append(figure(BENCH, "ratio_vs_mink", median(times) / median(mink_t), "x", **extra))
    out.append(figure(BENCH, "ratio_vs_placo", median(times) / median(placo_t), "x", **extra))
    return out
