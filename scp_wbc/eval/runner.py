"""Closed-loop episode runner: policy -> method -> controller -> MuJoCo plant.

Rates (paper Section IV): the plant steps at 1 kHz and the controller runs every tick; the
policy sees the latest ``T_o = 2`` observations at 10 Hz and its intents are executed
``T_a = 8`` policy steps at a time.

No stall while the policy runs: the next inference is requested at the 10 Hz step where
``lead_steps`` of the current segment's ``T_a`` actions are left, and the new segment takes
over when the current one has run its ``T_a`` steps, or at ``t_request + latency`` if that is
later (simulated s, rounded up to whole ticks), where ``latency`` is the measured wall time
of inference + mapping + DMP fit (``latency: measured``) or a fixed figure. Meanwhile the
current segment keeps running (it covers all ``T_p`` intents, so a late segment never leaves
the controller without a reference); the intents whose time has passed at the take-over are
skipped.

Every stage's wall time is logged (policy, mapping, dmp fit, controller, plant, stains,
render, viz, contact_frame) in the run record's ``timing``.
"""

from __future__ import annotations

import copy
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from scp_wbc import quaternion as qt
from scp_wbc.methods.base import Command, Intents, Method, RobotState


class RunnerError(ValueError):
    """Bad runner options."""


@dataclass
class Disturbances:
    """Robustness options: the world differs from where the demonstrations were taken.

    ``surface_offset`` m moves the surface along its normal (+ = towards the robot);
    ``surface_shift`` (3,) m moves it in the world; ``surface_tilt_deg`` tilts it about its
    local x axis (through the surface centre); ``torque_noise_std`` N m is added to the
    measured joint torques; a push of ``push_force`` N (world) is applied on the tool for
    ``push_duration`` s starting ``push_delay`` s after the first contact (mid-stroke).
    """

    surface_offset: float = 0.0
    surface_shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    surface_tilt_deg: float = 0.0
    torque_noise_std: float = 0.0
    push_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    push_delay: float = 1.0
    push_duration: float = 0.2

    @property
    def moves_surface(self) -> bool:
        return bool(self.surface_offset or any(self.surface_shift) or self.surface_tilt_deg)

    @property
    def pushes(self) -> bool:
        return bool(np.any(np.asarray(self.push_force) != 0.0))

    def as_dict(self) -> dict[str, Any]:
        return {"surface_offset": self.surface_offset, "surface_shift": list(self.surface_shift),
                "surface_tilt_deg": self.surface_tilt_deg, "torque_noise_std": self.torque_noise_std,
                "push_force": list(self.push_force), "push_delay": self.push_delay,
                "push_duration": self.push_duration}


@dataclass
class LoopConfig:
    """Closed-loop rates and scheduling.

    ``lead_steps``: request the next inference when this many of the current ``action_horizon``
    actions remain (policy steps). ``latency``: ``"measured"`` (wall time of inference, mapping
    and fitting, accounted in simulated time) or a fixed value in s (deterministic runs).
    ``time_budget`` s (default: the task's). ``record_hz``: run-log rate (default the task's).
    ``render``: render the policy cameras (always on when a policy is used).
    ``stop_when_clean``: end the episode as soon as every stain is removed.
    ``guard_impedance``: in impedance mode, keep the joint accelerations implied by the
    impedance torque inside the controller's position-viability and velocity bounds
    (:func:`guard_joint_limits`), as the QP does for the other methods.
    ``contact_frame``: where the controller's contact frame (surface point and normal) is taken.
    ``"reference"``: the method's, under the reference. ``"tool"``: of the contact frames the
    method commanded over the last ``contact_lookback`` s (the path the reference has traced), the
    one whose surface point is nearest the tool (:class:`ContactFrameTracker`). While the tool
    tracks its reference the two agree; when it lags behind on a curved surface (a joint at its
    velocity limit, friction), the force is regulated and the approach bounded along the normal
    under the tool, not along the normal a few cm ahead of it.
    ``controller_options``: ``KEY=VALUE`` overrides of the task's controller block
    (:class:`~scp_wbc.control.config.ControllerConfig`, e.g. ``normal_alignment.kp=1000``),
    applied after the method's own changes.
    """

    dt: float = 1e-3
    policy_hz: float = 10.0
    obs_horizon: int = 2
    action_horizon: int = 8
    lead_steps: int = 1
    latency: str | float = "measured"
    max_latency: float = 0.5
    time_budget: float | None = None
    record_hz: float | None = None
    render: bool = True
    stop_when_clean: bool = True
    stop_on_unsafe: bool = True
    settle_time: float = 0.3
    stain_every: int = 2
    contact_cmd_distance: float = 0.005
    guard_impedance: bool = True
    contact_frame: str = "tool"
    contact_lookback: float = 1.0
    controller_options: list[str] = field(default_factory=list)

    def validate(self) -> None:
        if not (0 < self.dt <= 0.01):
            raise RunnerError(f"loop.dt: expected 0 < dt <= 0.01 s, got {self.dt}")
        if self.obs_horizon < 1 or self.action_horizon < 1:
            raise RunnerError("loop: obs_horizon and action_horizon must be >= 1")
        if not (0 <= self.lead_steps < self.action_horizon):
            raise RunnerError(f"loop.lead_steps: expected 0 <= lead < action_horizon ({self.action_horizon}), "
                              f"got {self.lead_steps}")
        if self.latency != "measured" and not (isinstance(self.latency, (int, float)) and self.latency >= 0):
            raise RunnerError(f"loop.latency: expected 'measured' or seconds >= 0, got {self.latency!r}")
        if self.contact_frame not in CONTACT_FRAMES:
            raise RunnerError(f"loop.contact_frame: expected one of {list(CONTACT_FRAMES)}, got {self.contact_frame!r}")
        if not self.contact_lookback >= 0.0:
            raise RunnerError(f"loop.contact_lookback: expected >= 0 s, got {self.contact_lookback}")


#: where the controller's contact frame is taken (:attr:`LoopConfig.contact_frame`)
CONTACT_FRAMES = ("tool", "reference")


class ContactFrameTracker:
    """The commanded contact frame nearest the tool, among those of the last ``capacity`` stored.

    :meth:`update` takes the method's contact point and normal of this tick (world, m; unit normal,
    free side), stores every ``stride``-th one in a ring buffer and returns, of the stored ones and
    this tick's, the pair whose point is nearest (Euclidean) the tool point. The points a method
    commands lie on its surface (model) under the reference, so the nearest one is the surface under
    a tool that lags its reference along the path (at 1 kHz and ``stride`` 10 the stored points lie
    1.5 mm apart at 0.15 m/s).
    """

    def __init__(self, capacity: int, stride: int = 10) -> None:
        self.capacity = max(1, int(capacity))
        self.stride = max(1, int(stride))
        self._points = np.zeros((self.capacity, 3))
        self._normals = np.zeros((self.capacity, 3))
        self.reset()

    def reset(self) -> None:
        self._n = 0
        self._head = 0
        self._calls = 0

    def update(self, point: np.ndarray, normal: np.ndarray, tool_point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Store ``(point, normal)`` (every ``stride``-th call) and return (point (3,), normal (3,))
        nearest ``tool_point`` (3,): this call's own pair unless a stored one is nearer."""
        if self._calls % self.stride == 0:
            self._points[self._head] = point
            self._normals[self._head] = normal
            self._head = (self._head + 1) % self.capacity
            self._n = min(self._n + 1, self.capacity)
        self._calls += 1
        d = self._points[:self._n] - tool_point
        d2 = (d * d).sum(axis=1)
        i = int(d2.argmin())
        e = np.asarray(point, float) - tool_point
        if float(e @ e) <= float(d2[i]):
            return np.array(point, float), np.array(normal, float)
        return self._points[i].copy(), self._normals[i].copy()


class StageTimer:
    """Accumulated wall time (s) and call count per named stage."""

    def __init__(self) -> None:
        self.total: dict[str, float] = {}
        self.count: dict[str, int] = {}
        self.samples: dict[str, list[float]] = {}

    def add(self, stage: str, seconds: float, keep: bool = False) -> None:
        self.total[stage] = self.total.get(stage, 0.0) + seconds
        self.count[stage] = self.count.get(stage, 0) + 1
        if keep:
            self.samples.setdefault(stage, []).append(seconds)

    def summary(self) -> dict[str, dict[str, float]]:
        out = {}
        for k, tot in self.total.items():
            n = self.count[k]
            s = self.samples.get(k)
            out[k] = {"total_s": tot, "calls": n, "mean_ms": 1e3 * tot / max(n, 1)}
            if s:
                out[k]["max_ms"] = 1e3 * max(s)
                out[k]["median_ms"] = 1e3 * float(np.median(s))
        return out


@dataclass
class EpisodeLog:
    """Everything the loop recorded, sampled at ``record_hz`` (world frame, SI units)."""

    time: list[float] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)
    dq: list[np.ndarray] = field(default_factory=list)
    tau: list[np.ndarray] = field(default_factory=list)
    tool_pos: list[np.ndarray] = field(default_factory=list)
    tool_quat: list[np.ndarray] = field(default_factory=list)
    ref_pos: list[np.ndarray] = field(default_factory=list)
    ref_quat: list[np.ndarray] = field(default_factory=list)
    force_est: list[float] = field(default_factory=list)
    force_gt: list[float] = field(default_factory=list)
    in_contact: list[bool] = field(default_factory=list)
    contact_cmd: list[bool] = field(default_factory=list)
    stroke: list[int] = field(default_factory=list)
    stains_remaining: list[int] = field(default_factory=list)
    surface_distance: list[float] = field(default_factory=list)
    ori_error: list[float] = field(default_factory=list)
    segments: list[dict[str, Any]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    fallback_ticks: int = 0

    def arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for k, v in self.__dict__.items():
            if isinstance(v, list) and k not in ("segments", "events"):
                out[k] = np.asarray(v)
        return out


@dataclass
class EpisodeResult:
    """One closed-loop episode: the log, stain state, timing and a metrics-ready summary."""

    task: str
    robot: str
    method: str
    seed: int
    log: EpisodeLog
    stains: Any
    sim_time: float
    wall_time: float
    timing: dict[str, dict[str, float]]
    clean: bool
    unsafe_events: list[dict[str, Any]]
    n_strokes: int
    disturbances: dict[str, Any]
    surface: Any = None
    time_budget: float = 0.0
    ended: str = ""
    residue: list[dict[str, Any]] | None = None

    @property
    def rtf(self) -> float:
        """Real-time factor: simulated seconds per wall second."""
        return self.sim_time / max(self.wall_time, 1e-9)


def stains_left(stains: Any) -> dict[str, Any]:
    """Where a :class:`~scp_wbc.sim.stains.StainField` was left: ``cells_left_xy``, the stained
    cells' centres (surface-local (x, y), m, to 0.1 mm), and ``cells_left_part_wiped``, how many
    of them had some but not all of the valid passes their stain needs."""
    part = np.asarray(stains.dirty, bool) & (np.asarray(stains.need) < np.asarray(stains.initial_need))
    return {"cells_left_xy": np.round(stains.dirty_points(), 4).tolist(), "cells_left_part_wiped": int(part.sum())}


def to_run_log(result: "EpisodeResult", extra_meta: dict[str, Any] | None = None) -> Any:
    """The episode as a :class:`scp_wbc.eval.log.RunLog` (what every metric reads)."""
    from scp_wbc.eval.log import RunLog

    lg = result.log
    n = len(lg.time)
    nj = len(lg.q[0]) if n else 0
    st = result.stains
    meta = {"task": result.task, "robot": result.robot, "method": result.method, "seed": result.seed,
            "n_cells": int(st.n_initial), "time_budget": result.time_budget, "sim_time": result.sim_time,
            "wall_time": result.wall_time, "rtf": result.rtf, "ended": result.ended,
            "n_strokes": result.n_strokes, "disturbances": result.disturbances, "timing": result.timing,
            "segments": lg.segments, "loop_events": lg.events, "fallback_ticks": lg.fallback_ticks,
            **stains_left(st)}
    if result.residue is not None:
        meta["residue_views"] = result.residue
    if extra_meta:
        meta.update(extra_meta)

    def arr(x, shape):
        return np.asarray(x, float).reshape(shape)

    return RunLog(time=arr(lg.time, (n,)), q=arr(lg.q, (n, nj)), dq=arr(lg.dq, (n, nj)), tau=arr(lg.tau, (n, nj)),
                  tool_pos=arr(lg.tool_pos, (n, 3)), tool_quat=arr(lg.tool_quat, (n, 4)),
                  force_est=arr(lg.force_est, (n,)), force_gt=arr(lg.force_gt, (n,)),
                  in_contact=np.asarray(lg.in_contact, bool).reshape(n), contact_cmd=np.asarray(lg.contact_cmd, bool).reshape(n),
                  stroke_id=np.asarray(lg.stroke, np.int64).reshape(n),
                  stains_remaining=np.asarray(lg.stains_remaining, np.int64).reshape(n),
                  surface_distance=arr(lg.surface_distance, (n,)), ori_error=arr(lg.ori_error, (n,)),
                  cell_wipes=np.asarray(st.wipe_count)[np.asarray(st.initial, bool)],
                  events=list(result.unsafe_events), meta=meta,
                  ref_pos=arr(lg.ref_pos, (n, 3)) if len(lg.ref_pos) == n else None,
                  ref_quat=arr(lg.ref_quat, (n, 4)) if len(lg.ref_quat) == n else None)


def displaced_task(task: Any, dist: Disturbances) -> Any:
    """Copy of ``task`` whose surface pose is moved/tilted by ``dist`` (the demonstrations' is not)."""
    if not dist.moves_surface:
        return task
    from scp_wbc.sim.surfaces import pose_matrix as surf_pose

    new = copy.deepcopy(task)
    new.source = getattr(task, "source", "")
    spec = new.surface
    P = np.asarray(surf_pose(spec.pose.xyz, spec.pose.rpy_deg), float)
    n = P[:3, 2]
    a = math.radians(dist.surface_tilt_deg)
    Rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    Pn = P.copy()
    Pn[:3, :3] = P[:3, :3] @ Rx
    Pn[:3, 3] = P[:3, 3] + dist.surface_offset * n + np.asarray(dist.surface_shift, float)
    from scipy.spatial.transform import Rotation

    spec.pose.xyz = tuple(float(x) for x in Pn[:3, 3])
    spec.pose.rpy_deg = tuple(float(x) for x in Rotation.from_matrix(Pn[:3, :3]).as_euler("xyz", degrees=True))
    return new


def _merge(cfg: Any, overrides: dict[str, Any]) -> Any:
    """Copy of dataclass ``cfg`` with nested ``overrides`` applied."""
    out = copy.deepcopy(cfg)
    for k, v in overrides.items():
        if isinstance(v, dict):
            setattr(out, k, _merge(getattr(out, k), v))
        else:
            setattr(out, k, v)
    return out


def alignment_errors(surface: Any, T_tool: np.ndarray, tool_type: str, nominal_angle: float
                     ) -> tuple[float, float, np.ndarray]:
    """(signed distance m, orientation error rad, normal) of the tool on the true ``surface``.

    Orientation error: sponge, the angle between tool z and ``-n``; squeegee, the deviation of
    the blade tilt about tool x from the nominal angle (either sign) combined with the roll
    about tool y: ``hypot(| |alpha| - nominal |, beta)``.
    """
    from scp_wbc.sim.stains import contact_angles

    x, y, d = surface.project(T_tool[:3, 3])
    n = np.asarray(surface.normal(float(np.asarray(x)), float(np.asarray(y))), float).reshape(3)
    R = T_tool[:3, :3]
    if tool_type == "squeegee":
        a, b = contact_angles(R, n)
        err = float(np.hypot(abs(abs(a) - abs(nominal_angle)), b))
    else:
        err = float(np.arccos(np.clip(-(R[:, 2] @ n), -1.0, 1.0)))
    return float(np.asarray(d)), err, n


class ClosedLoop:
    """One robot + task world with a method (and optionally a policy) in closed loop.

    Build once per (task, robot, method); :meth:`run` plays one episode for a stain field.
    ``policy`` exposes ``predict(obs_history, seed) -> scp_wbc.policy.intents.Intents`` and
    ``shape_meta.cameras``; methods with ``uses_policy = False`` (the expert) need none.
    ``viewer`` (optional) has ``every`` (ticks), ``start(loop, stains)``, ``update(loop, stains, t)``
    and ``finish(loop, stains, t)``.
    """

    def __init__(self, task: Any, robot: Any, method: Method, policy: Any = None, *,
                 loop: LoopConfig | None = None, disturbances: Disturbances | None = None,
                 viewer: Any = None, render_size: tuple[int, int] | None = None) -> None:
        self.loop = loop or LoopConfig()
        self.loop.validate()
        self.task = task
        self.robot = robot
        self.method = method
        self.policy = policy
        self.dist = disturbances or Disturbances()
        self.viewer = viewer
        if method.uses_policy and policy is None:
            raise RunnerError(f"method '{method.name}' needs a policy checkpoint")
        self.world_task = displaced_task(task, self.dist)
        self._render_size = render_size
        self.plant: Any = None
        self.controller: Any = None
        self.last_command: Command | None = None

    # ------------------------------------------------------------------ building
    def _build(self, seed: int) -> None:
        from scp_wbc.control import WholeBodyController
        from scp_wbc.expert.episode import controller_config_for
        from scp_wbc.sim.plant import Plant

        size = self._render_size or tuple(self.task.cameras.size)
        if self.plant is not None:
            self.plant.close()
        self.plant = Plant(self.robot, self.world_task, dt=self.loop.dt, torque_noise_std=self.dist.torque_noise_std,
                           seed=seed, render_size=size)
        cfg = _merge(controller_config_for(self.task), self.method.controller_overrides())
        if self.loop.controller_options:
            from scp_wbc.config import apply_overrides

            cfg = apply_overrides(cfg, list(self.loop.controller_options), "--controller-option")
        self.controller = WholeBodyController(self.robot, cfg, dt=self.loop.dt)
        self.controller_config = cfg

    def cameras(self) -> list[str]:
        sm = getattr(self.policy, "shape_meta", None)
        names = getattr(sm, "cameras", None) if sm is not None else None
        return list(names) if names is not None else list(self.plant.camera_names)

    # ------------------------------------------------------------------ observation
    def _observe(self, timer: StageTimer, stains: Any) -> Any:
        from scp_wbc.policy.intents import Observation

        t0 = time.perf_counter()
        images = {}
        if self.method.uses_policy and self.loop.render:
            self._drawer.draw()
            images = {c: self.plant.render(c) for c in self.cameras()}
        timer.add("render", time.perf_counter() - t0)
        T = self.method.observed_tool_pose(self.plant.tool_pose())
        return Observation(images=images, tool_pos=T[:3, 3].copy(), tool_quat=qt.quat_from_matrix(T[:3, :3]),
                           joint_pos=self.plant.q.copy(), force_est=float(self._force_est))

    def robot_state(self) -> RobotState:
        """Measured robot state for planning (world frame)."""
        T = self.plant.tool_pose()
        J = self.robot.frame_jacobian(self.plant.q)
        pts = np.asarray(self._contact_points[-2000:]) if self._contact_points else None
        return RobotState(q=self.plant.q.copy(), dq=self.plant.dq.copy(), tool_pose=T,
                          tool_twist=J @ self.plant.dq, force_normal=float(self._force_est), contact_points=pts)

    # ------------------------------------------------------------------ main loop
    def run(self, stains: Any, *, seed: int = 0, q0: np.ndarray | None = None,
            progress: Callable[[float], None] | None = None) -> EpisodeResult:
        """Play one episode on the stain field ``stains`` (reset here); returns the result."""
        from scp_wbc.control.reference import ContactFrame, Reference
        from scp_wbc.expert.episode import StainDrawer
        from scp_wbc.sim.stains import SafetyMonitor, StrokeSegmenter

        loop = self.loop
        self._build(seed)
        plant, ctrl, method = self.plant, self.controller, self.method
        stains.reset()
        task = self.task
        surface = plant.surface
        tool_type = str(getattr(task.tool, "type", "sponge"))
        nominal = math.radians(float(getattr(task.contact, "nominal_angle_deg", 0.0) or 0.0))
        budget = float(loop.time_budget if loop.time_budget is not None else task.episode.time_budget)
        record_hz = float(loop.record_hz or task.episode.record_hz)
        dt = loop.dt
        n_ticks = int(round(budget / dt))
        policy_every = max(1, int(round(1.0 / (loop.policy_hz * dt))))
        record_every = max(1, int(round(1.0 / (record_hz * dt))))
        stain_every = max(1, int(loop.stain_every))
        start_event = None
        if q0 is None:
            q0, start_event = self.start_configuration()
        plant.reset(q0)
        ctrl.reset(q0)
        timer = StageTimer()
        log = EpisodeLog()
        if start_event:
            log.events.append({"t": 0.0, "event": start_event})
        self._force_est = 0.0
        self._contact_points: list[np.ndarray] = []
        self._drawer = StainDrawer(plant, stains, task.stains.color)
        self._drawer.draw(force=True)
        self._n_infer = 0
        obs_hist: deque = deque(maxlen=loop.obs_horizon)
        method.reset(None, self.robot_state(), 0.0)
        if hasattr(method, "attach"):
            method.attach(self, stains, seed)
        if self.viewer is not None:
            self.viewer.start(self, stains)

        settle_ticks = int(round(loop.settle_time / dt))
        next_request_tick = int(math.ceil(settle_ticks / policy_every)) * policy_every
        pending: tuple[int, Any] | None = None  # (activation tick, segment)
        safety = SafetyMonitor(task.contact.over_force, self.robot.q_min, self.robot.q_max)
        segmenter = StrokeSegmenter()
        first_contact_t: float | None = None
        push_state = 0  # 0 before, 1 pushing, 2 done
        tau_meas = np.zeros(self.robot.n)
        k = 0
        ended = "budget"
        cmd: Command = method.reference(0.0)
        contact = plant.contact()
        frames = ContactFrameTracker(int(round(loop.contact_lookback / (10 * dt))) + 1, stride=10)
        T_tool = plant.tool_pose()
        perf = time.perf_counter
        wall0 = perf()  # the real-time factor counts the loop only (not building the world)
        for k in range(n_ticks):
            t = k * dt
            # -- observations and inference (10 Hz) ---------------------------------------
            if method.uses_policy and k % policy_every == 0:
                obs_hist.append(self._observe(timer, stains))
                if k >= next_request_tick and pending is None:
                    seg, act_tick = self._infer(list(obs_hist), t, k, timer, seed)
                    pending = (act_tick, seg)
                    # requests every T_a policy steps, each lead steps (or the latency) before
                    # its hand-over: every segment runs T_a steps and nothing waits
                    next_request_tick = k + loop.action_horizon * policy_every
            if pending is not None and k >= pending[0]:
                info = pending[1].info
                log.segments.append({"t_request": info.get("t_request"), "t_active": t,
                                     "latency_s": info.get("latency_s"), "wall_latency_s": info.get("wall_latency_s"),
                                     "timing": info.get("timing", {}), **_segment_points(pending[1])})
                pending = None
            # -- reference --------------------------------------------------------------------
            cmd = method.reference(t)
            if loop.contact_frame == "tool" and cmd.contact_normal is not None and cmd.contact_point is not None:
                f0 = perf()
                cmd.contact_point, cmd.contact_normal = frames.update(cmd.contact_point, cmd.contact_normal,
                                                                     T_tool[:3, 3])
                timer.add("contact_frame", perf() - f0)
            self.last_command = cmd
            impedance = cmd.mode == "impedance"
            ref = Reference(pose=cmd.virtual_target if impedance and cmd.virtual_target is not None else cmd.pose,
                            twist=cmd.twist, accel=cmd.accel, force_normal=cmd.force_normal,
                            stiffness=cmd.stiffness if impedance else None,
                            stiffness_frame=cmd.stiffness_frame if impedance else None)
            contact_frame = None
            if cmd.contact_normal is not None:
                contact_frame = ContactFrame(point=cmd.contact_point, normal=cmd.contact_normal,
                                             active=bool(cmd.contact_active))
            # -- controller --------------------------------------------------------------------
            c0 = perf()
            tau, status = ctrl.update(plant.q, plant.dq, tau_meas, ref, contact_frame)
            if impedance and loop.guard_impedance:
                tau = guard_joint_limits(ctrl, tau)
            c1 = perf()
            timer.add("controller", c1 - c0)
            if status.fallback:
                log.fallback_ticks += 1
            # -- disturbances ----------------------------------------------------------------
            if self.dist.pushes and first_contact_t is not None and push_state < 2:
                t_push = first_contact_t + self.dist.push_delay
                if push_state == 0 and t >= t_push:
                    plant.apply_external_wrench(np.asarray(self.dist.push_force, float))
                    push_state = 1
                    log.events.append({"t": t, "event": "push_start"})
                elif push_state == 1 and t >= t_push + self.dist.push_duration:
                    plant.clear_external_wrench()
                    push_state = 2
                    log.events.append({"t": t, "event": "push_end"})
            # -- plant -------------------------------------------------------------------------
            plant.step(tau)
            c2 = perf()
            timer.add("plant", c2 - c1)
            tau_meas = plant.measured_torque()
            self._force_est = estimated_normal_force(ctrl, cmd)
            # -- stains, strokes and safety ----------------------------------------------------
            T_tool = plant.tool_pose()
            if k % stain_every == 0:
                contact = plant.contact()
                if contact.in_contact and first_contact_t is None:
                    first_contact_t = t
                if contact.in_contact and k % 20 == 0 and self._force_est > 1.0:
                    self._contact_points.append(T_tool[:3, 3].copy())
                stains.update(contact, T_tool, surface, task.tool, task.contact)
                sid, new = segmenter.update(bool(contact.in_contact), T_tool[:3, 3], t)
                if new:
                    stains.begin_stroke(sid)
                elif sid < 0:
                    stains.end_stroke()
                safety.check(t, contact, plant.q)
            c3 = perf()
            timer.add("stains", c3 - c2)
            stop = None
            if loop.stop_when_clean and stains.clean:
                stop = "clean"
            elif loop.stop_on_unsafe and safety.events:
                stop = "unsafe"
            elif getattr(method, "finished", False):
                stop = "method_done"
            # -- log -------------------------------------------------------------------------
            if k % record_every == 0 or stop is not None or k == n_ticks - 1:
                d, ori, _ = alignment_errors(surface, T_tool, tool_type, nominal)
                if cmd.contact_normal is None:  # methods without a contact plan: reference near the surface
                    asked = alignment_errors(surface, cmd.pose, tool_type, nominal)[0] <= loop.contact_cmd_distance
                else:
                    asked = bool(cmd.contact_active)
                log.time.append(t)
                log.q.append(plant.q.copy())
                log.dq.append(plant.dq.copy())
                log.tau.append(tau_meas.copy())
                log.tool_pos.append(T_tool[:3, 3].copy())
                log.tool_quat.append(qt.quat_from_matrix(T_tool[:3, :3]))
                log.ref_pos.append(cmd.pose[:3, 3].copy())
                log.ref_quat.append(qt.quat_from_matrix(cmd.pose[:3, :3]))
                log.force_est.append(self._force_est)
                log.force_gt.append(float(contact.force_normal))
                log.in_contact.append(bool(contact.in_contact))
                log.contact_cmd.append(asked)
                log.stroke.append(segmenter.stroke)
                log.stains_remaining.append(stains.n_remaining)
                log.surface_distance.append(d)
                log.ori_error.append(ori)
                timer.add("log", perf() - c3)
            if self.viewer is not None and k % self.viewer.every == 0:
                v0 = perf()
                self.viewer.update(self, stains, t)
                timer.add("viz", perf() - v0)
            if progress is not None and k % 1000 == 0:
                progress(t)
            if stop is not None:
                ended = stop
                break
        stains.end_stroke()
        unsafe = [e.to_json() for e in safety.events]
        sim_time = (k + 1) * dt
        log.events.append({"t": sim_time, "event": f"end:{ended}"})
        residue = self._residue(stains) if not stains.clean else None
        if self.viewer is not None:
            self.viewer.finish(self, stains, sim_time)
        return EpisodeResult(task=task.name, robot=self.robot.name, method=method.name, seed=seed, log=log,
                             stains=stains, sim_time=sim_time, wall_time=time.perf_counter() - wall0,
                             timing=timer.summary(), clean=bool(stains.clean), unsafe_events=unsafe,
                             n_strokes=segmenter.count, disturbances=self.dist.as_dict(), surface=surface,
                             time_budget=budget, ended=ended, residue=residue)

    def start_configuration(self) -> tuple[np.ndarray, str | None]:
        """Where an episode starts (rad): the demonstrations' start, above the task's own surface.

        A moved surface does not move the robot's start, as a robot starts from its usual pose
        whatever the world did (the approach IK of a surface tilted by half a degree may land on
        the arm's mirrored solution, a start the policy never saw). Only when that start would
        leave the tool less than half the approach height above the moved surface does the
        episode start above the moved one instead; the second value then names that
        (``start:moved_approach``, a log event), else it is None.
        """
        from scp_wbc.expert.episode import start_configuration

        q0 = start_configuration(self.robot, self.task, seed=0)  # mounts the task's tool
        if not self.dist.moves_surface:
            return q0, None
        p = self.robot.frame_pose(q0)[:3, 3]
        d = float(np.asarray(self.world_task.make_surface(self.robot.base_pose).project(p)[2]))
        if d >= 0.5 * float(getattr(getattr(self.task, "approach", None), "height", 0.05)):
            return q0, None
        return start_configuration(self.robot, self.world_task, seed=0), "start:moved_approach"

    def _residue(self, stains: Any) -> list[dict[str, Any]] | None:
        """What the policy's cameras show of the stain left, at the last state
        (:func:`scp_wbc.eval.residue.residue_views`); None for a method that renders nothing."""
        from scp_wbc.eval.residue import residue_views

        if not (self.method.uses_policy and self.loop.render):
            return None
        self._drawer.draw()
        views = residue_views(self.plant, self.plant.stain_texture(), self.plant.base_texture(), self.cameras(),
                              crop=self._policy_crop())
        return [v.to_json() for v in views]

    def _policy_crop(self) -> tuple[int, int] | None:
        """The policy's centre crop in rendered pixels (its ``encoder.crop`` scaled from its
        ``encoder.image_size`` to the render size); None for a policy without one."""
        enc = getattr(getattr(self.policy, "cfg", None), "encoder", None)
        if enc is None or getattr(enc, "crop", None) is None:
            return None
        h, w = self._render_size or tuple(self.task.cameras.size)
        (ih, iw), (ch, cw) = enc.image_size, enc.crop
        return int(round(ch * h / ih)), int(round(cw * w / iw))

    def _infer(self, obs_hist: list[Any], t: float, k: int, timer: StageTimer, seed: int) -> tuple[Any, int]:
        """Policy inference + the method's planning; returns (segment, activation tick).

        Latency accounting: the take-over time is ``t + max(lead, latency)`` with lead =
        ``lead_steps`` policy steps and latency = measured inference wall time + the previous
        planning wall time (``latency: measured``; planning needs the take-over time before it
        runs), or the fixed ``loop.latency``; latency is capped at ``loop.max_latency`` and the
        result rounded up to whole ticks.
        """
        loop = self.loop
        if hasattr(self.policy, "set_time"):  # scripted / replay policies read the clock
            self.policy.set_time(t)
        w0 = time.perf_counter()
        pred = self.policy.predict(obs_hist, seed=seed * 100003 + self._n_infer)
        w1 = time.perf_counter()
        self._n_infer += 1
        timer.add("policy", w1 - w0, keep=True)
        intents = intents_from_policy(pred, t)
        if loop.latency == "measured":
            lat = (w1 - w0) + getattr(self, "_plan_time_est", 0.0)
        else:
            lat = float(loop.latency)
        lat = min(lat, loop.max_latency)
        lead_ticks = loop.lead_steps * int(round(1.0 / (loop.policy_hz * loop.dt)))
        act_tick = k + max(1, lead_ticks, int(math.ceil(lat / loop.dt - 1e-9)))
        robot_state = self.robot_state()
        p0 = time.perf_counter()
        seg = self.method.plan(intents, robot_state, act_tick * loop.dt)
        p1 = time.perf_counter()
        self._plan_time_est = p1 - p0
        for stage, secs in seg.info.get("timing", {}).items():
            timer.add(stage, secs, keep=True)
        timer.add("plan", p1 - p0, keep=True)
        seg.info["t_request"] = t
        seg.info["latency_s"] = act_tick * loop.dt - t
        seg.info["wall_latency_s"] = (w1 - w0) + (p1 - p0)
        return seg, act_tick


def _segment_points(seg: Any) -> dict[str, Any]:
    """What a segment was made from, for the run log: the policy's intent positions and, where
    the method maps them (SCP), the mapped positions; world, m, rounded to 0.1 mm."""
    out: dict[str, Any] = {}
    it = getattr(seg, "intents", None)
    if it is not None and getattr(it, "positions", None) is not None:
        out["intents"] = np.round(np.asarray(it.positions, float), 4).tolist()
    mp = getattr(seg, "mapped_positions", None)
    if mp is not None:
        out["mapped"] = np.round(np.asarray(mp, float), 4).tolist()
    return out


def intents_from_policy(pred: Any, t_obs: float) -> Intents:
    """Policy output (``scp_wbc.policy.intents.Intents`` or a mapping) -> method intents at absolute times."""
    get = (lambda k: pred.get(k)) if isinstance(pred, dict) else (lambda k: getattr(pred, k, None))
    pos = np.asarray(get("positions"), float)
    dt = float(get("dt") or 0.1)
    times = t_obs + dt * np.arange(1, len(pos) + 1)
    lat = get("latency_ms")
    return Intents(times=times, positions=pos, quats=np.asarray(get("quats"), float), force=get("force"),
                   stiffness=get("stiffness"), target_offset=get("vt_offset"),
                   latency_s=float(lat) / 1e3 if lat is not None else 0.0)


def guard_joint_limits(ctrl: Any, tau: np.ndarray) -> np.ndarray:
    """Clip the joint accelerations that ``tau`` (N m) produces to the controller's joint
    position-viability and velocity bounds, then to the torque limits.

    ``qdd = M^-1 (tau - h)`` is clipped component-wise to ``[lb, ub]`` of
    ``ctrl.position_limit`` / ``ctrl.velocity_limit`` at the controller's current state and
    mapped back, ``tau' = M qdd + h``; with ``controller.limits.external_torque`` the position
    bounds (and with ``velocity_external_torque`` the velocity bounds) brake against the observer's
    external torque as in the QP. Leaves ``tau`` unchanged
    while no bound binds.
    """
    st = ctrl.state
    dt = ctrl.dt
    M, h = st.M, st.h
    qdd = np.linalg.solve(M, np.asarray(tau, float) - h)
    ctrl.set_limit_disturbances(st)
    pb = ctrl.position_limit.compute_bounds(st, dt)
    vb = ctrl.velocity_limit.compute_bounds(st, dt)
    lb = np.maximum(pb.lower, vb.lower)
    ub = np.minimum(pb.upper, vb.upper)
    ok = lb <= ub
    clipped = np.where(ok, np.clip(qdd, lb, ub), qdd)
    if np.array_equal(clipped, qdd):
        return tau
    out = M @ clipped + h
    lim = ctrl.robot.tau_max
    return np.clip(out, -lim, lim)


def estimated_normal_force(ctrl: Any, cmd: Command) -> float:
    """The controller's estimated normal force (N, >= 0) along the reference's normal (or -tool z)."""
    est = getattr(ctrl, "estimator", None)
    if est is None:
        return 0.0
    n = cmd.contact_normal if cmd.contact_normal is not None else -cmd.pose[:3, 2]
    try:
        return max(0.0, float(est.normal_force(n)))
    except Exception:  # noqa: BLE001 - an estimator that is not ready yet reads as no force
        return 0.0
