"""Shared plant scenarios for the controller tests (MuJoCo plant, 1 kHz)."""

import numpy as np

from scp_wbc.control import ContactFrame, Reference, WholeBodyController
from scp_wbc.robot import load_robot
from scp_wbc.robot.ik import PoseIK
from scp_wbc.sim.plant import Plant, PlantMismatch
from scp_wbc.sim.task import load_task


def surface_pose(surface, x, y, height=0.0):
    """Tool pose on the surface at local (x, y): tool z = -n, tool x along the local x tangent."""
    n = surface.normal(x, y)
    F = surface.frame(x, y)
    T = np.eye(4)
    T[:3, 0] = F[:, 0]
    T[:3, 2] = -n
    T[:3, 1] = np.cross(T[:3, 2], T[:3, 0])
    T[:3, 3] = surface.point(x, y) + height * n
    return T


def make_plant(robot_name, task_name, mismatch=None, noise=0.0, seed=0):
    robot = load_robot(robot_name)
    task = load_task(task_name)
    plant = Plant(robot, task, render_size=None, mismatch=mismatch or PlantMismatch(), torque_noise_std=noise,
                  seed=seed)
    return robot, task, plant


def start_at(robot, plant, T):
    res = PoseIK(robot).solve(T)
    assert res.success
    plant.reset(res.q)
    return res.q


def contact_frame(surface, p_tool, active=True):
    x, y, _ = surface.project(p_tool)
    return ContactFrame(point=surface.point(x, y), normal=surface.normal(x, y), active=active)


def press_and_slide(robot_name, task_name, config_edit=None, mismatch=None, noise=0.0, force_ref=10.0,
                    hold=0.3, settle=1.0, length=0.2, speed=0.1, seed=0, blink=None, record=None):
    """Hold 2 cm above the surface (``hold`` s, contact inactive), approach and press with
    ``force_ref`` N (``settle`` s), then slide ``length`` m along the surface's local x at ``speed`` m/s.
    ``blink`` = (t0, t1) s switches the contact frame off over that window while the reference
    stays on the surface (the tool keeps pressing). Returns per-tick arrays over the slide:
    ground-truth normal force, estimated normal force, alignment error (rad), and the number of
    fallback ticks over the whole run. A dict ``record`` receives, per slide tick, ``lag`` (m: the
    reference's lead over the tool along the slide direction) and ``friction_force`` (N, from the
    controller's status)."""
    robot, task, plant = make_plant(robot_name, task_name, mismatch, noise, seed)
    s = plant.surface
    x0, y0 = -0.5 * length, 0.0
    q0 = start_at(robot, plant, surface_pose(s, x0, y0, 0.02))
    cfg = task.controller
    if config_edit is not None:
        config_edit(cfg)
    ctrl = WholeBodyController(robot, cfg, dt=plant.dt)
    ctrl.reset(q0)
    t_slide = hold + settle
    duration = t_slide + length / speed
    f_gt, f_est, align, fallbacks = [], [], [], 0
    for k in range(int(round(duration / plant.dt))):
        t = k * plant.dt
        x = x0 + speed * min(max(t - t_slide, 0.0), length / speed)
        v = speed if t_slide <= t < duration else 0.0
        T = surface_pose(s, x, y0, 0.02 if t < hold else 0.0)
        twist = np.zeros(6)
        twist[:3] = T[:3, 0] * v
        Tp = plant.tool_pose()
        off = blink is not None and blink[0] <= t < blink[1]
        cf = contact_frame(s, Tp[:3, 3], active=t >= hold and not off)
        tau, status = ctrl.update(plant.q, plant.dq, plant.measured_torque(),
                                  Reference(pose=T, twist=twist, force_normal=force_ref), cf)
        assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= robot.tau_max)
        fallbacks += status.fallback
        plant.step(tau)
        if t >= t_slide:
            c = plant.contact()
            f_gt.append(c.force_normal)
            f_est.append(ctrl.estimator.normal_force(cf.normal))
            Tp = plant.tool_pose()
            align.append(np.arccos(np.clip(-Tp[:3, 2] @ cf.normal, -1.0, 1.0)))
            if record is not None:
                record.setdefault("lag", []).append(float((T[:3, 3] - Tp[:3, 3]) @ T[:3, 0]))
                record.setdefault("friction_force", []).append(status.friction_force)
    return np.array(f_gt), np.array(f_est), np.array(align), fallbacks


def window_mean(x, ticks=10):
    """Mean over consecutive windows of ``ticks`` samples (10 ticks = 100 Hz at 1 kHz)."""
    m = len(x) // ticks
    return np.asarray(x[: m * ticks]).reshape(m, ticks).mean(axis=1)
