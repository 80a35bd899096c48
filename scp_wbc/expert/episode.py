"""One wiping episode: plant at 1 kHz, controller every tick, stains, safety, recording.

A *method* drives the controller: anything with ``reset(ctx)``, ``step(t, obs) ->
(Reference, ContactFrame | None)`` and a ``done`` property. The scripted operator is one
(:class:`ExpertMethod`); learned methods implement the same protocol. The runner records the
paper's streams: low-dim state at ``record_hz`` (120 Hz) and camera images at ``image_hz``
(10 Hz) with ``obs_index`` pointing at the aligned low-dim sample, and builds the
:class:`~scp_wbc.eval.log.RunLog` the metrics read.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from scp_wbc.control import WholeBodyController
from scp_wbc.control.reference import ContactFrame, Reference
from scp_wbc.eval.log import RunLog
from scp_wbc.expert.operator import OperatorConfig, ScriptedOperator
from scp_wbc.quaternion import quat_from_matrix
from scp_wbc.sim.stains import (SafetyMonitor, StainField, StainShape, StrokeSegmenter, contact_angles,
                                generate_stains, layout_to_json)


@dataclass
class Observation:
    """What a method sees at a tick (world frame, SI).

    ``images`` is filled at image ticks only (``None`` otherwise). ``stains`` is the ground-truth
    stain field: the scripted operator (the human) looks at it, learned methods must not.
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    tool_pose: np.ndarray
    force_est: float
    images: dict[str, np.ndarray] | None
    stains: StainField | None = None


@dataclass
class EpisodeContext:
    """Everything fixed during an episode, given to ``method.reset``."""

    task: Any
    robot: Any
    surface: Any
    stains: StainField
    controller: WholeBodyController
    plant: Any
    seed: int
    dt: float
    q0: np.ndarray


class Method(Protocol):
    """A policy that drives the whole-body controller."""

    def reset(self, ctx: EpisodeContext) -> None: ...

    def step(self, t: float, obs: Observation) -> tuple[Reference, ContactFrame | None]: ...

    @property
    def done(self) -> bool: ...


class ExpertMethod:
    """The scripted operator as a method (uses the ground-truth surface and stains)."""

    name = "expert"

    def __init__(self, config: OperatorConfig | None = None, seed: int | None = None):
        self.config = config
        self.seed = seed
        self.operator: ScriptedOperator | None = None

    def reset(self, ctx: EpisodeContext) -> None:
        seed = ctx.seed if self.seed is None else self.seed
        rng = np.random.default_rng([seed, 0x5C5E])
        self.operator = ScriptedOperator(ctx.task, ctx.surface, ctx.stains, rng, ctx.dt, self.config)
        self.operator.reset(ctx.plant.tool_pose(), ctx.plant.time)

    def step(self, t: float, obs: Observation) -> tuple[Reference, ContactFrame | None]:
        return self.operator.step(t, obs.tool_pose)

    @property
    def done(self) -> bool:
        return self.operator is not None and self.operator.done


@dataclass
class EpisodeConfig:
    """Runner settings: ``images`` renders cameras (needed for datasets), ``stain_every`` ticks
    between stain/contact updates, ``torque_noise_std`` N m on the measured torque,
    ``time_budget`` s (``None``: the task's), ``extra_time`` s allowed after the budget to finish
    lifting (not counted for success)."""

    images: bool = True
    stain_every: int = 4
    torque_noise_std: float = 0.0
    time_budget: float | None = None
    extra_time: float = 0.0
    record_hz: float | None = None
    image_hz: float | None = None


@dataclass
class EpisodeResult:
    """Recorded streams of one episode (dataset layout) and its :class:`RunLog`."""

    low_dim: dict[str, np.ndarray]
    images: dict[str, np.ndarray]
    obs_time: np.ndarray
    obs_index: np.ndarray
    log: RunLog
    meta: dict[str, Any] = field(default_factory=dict)


def prepare_robot_and_plant(robot: Any, task: Any, seed: int, torque_noise_std: float = 0.0,
                            render: bool = True) -> Any:
    """A :class:`~scp_wbc.sim.plant.Plant` for ``robot`` and ``task`` (the tool is mounted)."""
    from scp_wbc.sim.plant import Plant

    return Plant(robot, task, torque_noise_std=torque_noise_std, seed=seed,
                 render_size=tuple(task.cameras.size) if render else None)


def start_configuration(robot: Any, task: Any, seed: int = 0) -> np.ndarray:
    """Joint configuration with the tool at the task's approach pose (IK), turned about the tool
    axis so that the last joint sits mid-range (when that joint turns the tool about its axis):
    the operator can then turn the tool either way for its strokes."""
    from scp_wbc.robot.ik import approach_configuration, solve_pose_ik
    from scp_wbc.sim.tools import mount_tool

    mount_tool(robot, task.tool)
    q = approach_configuration(robot, task, seed=seed)
    T = robot.frame_pose(q)
    J = robot.frame_jacobian(q)
    s = float(J[3:, -1] @ T[:3, 2])
    if abs(s) > 0.9:
        mid = 0.5 * (robot.q_min[-1] + robot.q_max[-1])
        delta = s * (mid - q[-1])
        c, sn = np.cos(delta), np.sin(delta)
        Rz = np.eye(4)
        Rz[:2, :2] = [[c, -sn], [sn, c]]
        q_init = q.copy()
        q_init[-1] = mid
        res = solve_pose_ik(robot, T @ Rz, q0=q_init, seed=seed)
        if res.success:
            q = res.q
    return q


def controller_config_for(task: Any) -> Any:
    """The task's controller block, with the normal-alignment task off for a tilted tool.

    The normal-alignment task pulls the tool axis onto ``-n``; a squeegee held at a nominal
    blade tilt gets its orientation from the pose reference instead (frame task).
    """
    import copy

    cfg = copy.deepcopy(task.controller)
    if task.tool.type == "squeegee" and abs(float(task.contact.nominal_angle_deg)) > 0:
        cfg.normal_alignment.active = False
    return cfg


class StainDrawer:
    """Draws a :class:`StainField` into the plant's surface texture (redrawn when cells change)."""

    def __init__(self, plant: Any, stains: StainField, color=(0.1, 0.15, 0.75)):
        self.plant = plant
        self.stains = stains
        self.base = plant.base_texture()
        X, Y = plant.texture_pixel_coords()
        a, b = stains.size
        c = stains.cell_size
        nx, ny = stains.dirty.shape
        self.ii = np.clip(((X + a / 2) / (a / nx)).astype(int), 0, nx - 1)
        self.jj = np.clip(((Y + b / 2) / (b / ny)).astype(int), 0, ny - 1)
        self.color = (np.asarray(color) * 255).astype(np.uint8)
        self._version = None

    def draw(self, force: bool = False) -> None:
        if not force and self._version == self.stains.version:
            return
        img = self.base.copy()
        img[self.stains.dirty[self.ii, self.jj]] = self.color
        self.plant.set_stain_texture(img)
        self._version = self.stains.version


def run_episode(task: Any, robot: Any, method: Method, *, seed: int, layout: list[StainShape] | None = None,
                config: EpisodeConfig | None = None, plant: Any = None, q0: np.ndarray | None = None,
                progress: Callable[[float], None] | None = None) -> EpisodeResult:
    """Run one episode and return its recording and run log.

    Args:
        task: TaskConfig; robot: RobotModel (the tool gets mounted).
        method: drives the controller (e.g. :class:`ExpertMethod`).
        seed: episode seed (stain layout when ``layout`` is None, sensor noise, operator choices).
        layout: fixed stain layout (trial groups share one).
        config: runner settings.
        plant: a Plant to reuse for this task and robot (built if None).
        q0: start configuration (IK of the approach pose if None).
        progress: called with the episode time (s) now and then.
    """
    cfg = config or EpisodeConfig()
    rng = np.random.default_rng(seed)
    if plant is None:
        plant = prepare_robot_and_plant(robot, task, seed, cfg.torque_noise_std, render=cfg.images)
    else:
        plant._rng = np.random.default_rng(seed)
        plant.torque_noise_std = cfg.torque_noise_std
    surface = plant.surface
    spec = task.stains
    shapes = list(layout) if layout is not None else generate_stains(spec, surface.size, rng, task.source)
    stains = StainField(shapes, surface.size, spec.cell_size)
    if q0 is None:
        q0 = start_configuration(robot, task, seed=0)
    plant.reset(q0)
    dt = plant.dt
    ctrl = WholeBodyController(robot, controller_config_for(task), dt=dt)
    ctrl.reset(q0)
    ctx = EpisodeContext(task, robot, surface, stains, ctrl, plant, seed, dt, np.asarray(q0, float))
    method.reset(ctx)
    drawer = StainDrawer(plant, stains, spec.color) if cfg.images else None
    if drawer is not None:
        drawer.draw(force=True)
    safety = SafetyMonitor(task.contact.over_force, robot.q_min, robot.q_max)
    segmenter = StrokeSegmenter()
    budget = float(cfg.time_budget if cfg.time_budget is not None else task.episode.time_budget)
    t_stop = budget + cfg.extra_time
    rec_hz = float(cfg.record_hz or task.episode.record_hz)
    img_hz = float(cfg.image_hz or task.episode.policy_hz)
    cams = list(task.cameras.names) if cfg.images else []
    nominal_tilt = np.deg2rad(float(task.contact.nominal_angle_deg)) if task.tool.type == "squeegee" else 0.0
    n_total = int(round(t_stop / dt))
    cols: dict[str, list] = {k: [] for k in ("time", "q", "dq", "tau", "tool_pos", "tool_quat", "force_est",
                                             "force_gt", "in_contact", "contact_cmd", "stroke_id",
                                             "stains_remaining", "surface_distance", "ori_error")}
    imgs: dict[str, list] = {c: [] for c in cams}
    obs_time: list[float] = []
    obs_index: list[int] = []
    contact = plant.contact()
    tau_meas = plant.measured_torque()
    f_est = 0.0
    cf: ContactFrame | None = None
    last_quat = None
    t_clean = None
    for i in range(n_total + 1):
        t = i * dt
        T_tool = plant.tool_pose()
        q, dq = plant.q, plant.dq
        image_tick = bool(cams) and (int(np.floor(i * img_hz * dt + 1e-9)) > int(np.floor((i - 1) * img_hz * dt + 1e-9))
                                     or i == 0)
        images = None
        if image_tick:
            drawer.draw()
            images = {c: plant.render(c) for c in cams}
        obs = Observation(t, q, dq, tau_meas, T_tool, f_est, images, stains)
        if i % cfg.stain_every == 0:
            contact = plant.contact()
            stains.update(contact, T_tool, surface, task.tool, task.contact)
            sid, new = segmenter.update(contact.in_contact, T_tool[:3, 3], t)
            if new:
                stains.begin_stroke(sid)
            elif sid < 0:
                stains.end_stroke()
            safety.check(t, contact, q)
            if t_clean is None and stains.clean:
                t_clean = t
        record_tick = int(np.floor(i * rec_hz * dt + 1e-9)) > int(np.floor((i - 1) * rec_hz * dt + 1e-9)) or i == 0
        if record_tick or image_tick:
            quat = quat_from_matrix(T_tool[:3, :3])
            if last_quat is not None and float(quat @ last_quat) < 0:
                quat = -quat
            last_quat = quat
            x, y, d = surface.project(T_tool[:3, 3])
            n = np.asarray(surface.normal(x, y), float).reshape(3)
            if nominal_tilt:
                al, be = contact_angles(T_tool[:3, :3], n)
                ori = float(np.hypot(abs(al) - abs(nominal_tilt), be))
            else:
                ori = float(np.arccos(np.clip(-(T_tool[:3, 2] @ n), -1.0, 1.0)))
            cols["time"].append(t)
            cols["q"].append(q)
            cols["dq"].append(dq)
            cols["tau"].append(tau_meas)
            cols["tool_pos"].append(T_tool[:3, 3].copy())
            cols["tool_quat"].append(quat)
            cols["force_est"].append(f_est)
            cols["force_gt"].append(contact.force_normal)
            cols["in_contact"].append(contact.in_contact)
            cols["contact_cmd"].append(bool(cf.active) if cf is not None else False)
            cols["stroke_id"].append(segmenter.stroke)
            cols["stains_remaining"].append(stains.n_remaining)
            cols["surface_distance"].append(float(np.asarray(d)))
            cols["ori_error"].append(ori)
            if image_tick:
                for c in cams:
                    imgs[c].append(images[c])
                obs_time.append(t)
                obs_index.append(len(cols["time"]) - 1)
        if method.done or i == n_total:
            break
        ref, cf = method.step(t, obs)
        tau, status = ctrl.update(q, dq, tau_meas, ref, cf)
        f_est = float(status.force_estimate) if cf is not None and cf.active else \
            float(ctrl.estimator.normal_force(cf.normal if cf is not None else -T_tool[:3, 2]))
        plant.step(tau)
        tau_meas = plant.measured_torque()
        if progress is not None and i % 1000 == 0:
            progress(t)
    arr = {k: np.asarray(v) for k, v in cols.items()}
    events = [e.to_json() for e in safety.events]
    cell_wipes = stains.wipe_count[stains.initial]
    meta = {
        "task": task.name, "robot": robot.name, "seed": int(seed), "stain_layout": layout_to_json(shapes),
        "n_cells": stains.n_initial, "cells_left": stains.n_remaining, "time_budget": budget,
        "clean_time": t_clean, "duration": float(arr["time"][-1]) if len(arr["time"]) else 0.0,
        "unsafe_events": events, "strokes": int(segmenter.count),
    }
    log = RunLog(time=arr["time"], q=arr["q"], dq=arr["dq"], tau=arr["tau"], tool_pos=arr["tool_pos"],
                 tool_quat=arr["tool_quat"], force_est=arr["force_est"], force_gt=arr["force_gt"],
                 in_contact=arr["in_contact"].astype(bool), contact_cmd=arr["contact_cmd"].astype(bool),
                 stroke_id=arr["stroke_id"].astype(np.int32), stains_remaining=arr["stains_remaining"].astype(np.int32),
                 surface_distance=arr["surface_distance"], ori_error=arr["ori_error"], cell_wipes=cell_wipes,
                 events=events, meta=dict(meta))
    from scp_wbc.eval.metrics import success, wipe_times

    meta["success"] = success(log)
    meta["wipe_count"] = wipe_times(log)
    log.meta.update(success=meta["success"], wipe_count=meta["wipe_count"])
    low_dim = {
        "tool_pos": arr["tool_pos"].astype(np.float32), "tool_quat": arr["tool_quat"].astype(np.float32),
        "joint_pos": arr["q"].astype(np.float32), "joint_vel": arr["dq"].astype(np.float32),
        "joint_torque": arr["tau"].astype(np.float32), "force_est": arr["force_est"].astype(np.float32),
        "force_gt": arr["force_gt"].astype(np.float32), "in_contact": arr["in_contact"].astype(bool),
        "time": arr["time"].astype(np.float64),
    }
    images_out = {c: np.asarray(imgs[c], np.uint8).reshape(-1, *task.cameras.size, 3) for c in cams}
    return EpisodeResult(low_dim, images_out, np.asarray(obs_time, float), np.asarray(obs_index, np.int64), log, meta)
