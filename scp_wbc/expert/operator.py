"""Scripted operator: turns stroke plans into tick-by-tick controller references.

It plays the human teleoperator and uses the ground-truth surface and the stain cells (what a
human sees). A plan is a sequence of *moves* on the surface chart (local x, y, height above the
surface along the normal, tool yaw about the normal, blade tilt), each with a smooth speed
profile (raised-cosine ramps at both ends, cruise in the middle) and a normal-force profile.
The whole plan is sampled at the control rate once, so every tick is a table look-up:
pose (world), twist and acceleration feed-forward (finite differences of the sampled poses),
force reference and the contact frame.

Contact choreography per cluster: fly to ``lift_height`` above the first lane start, descend to
``hover`` m, switch force control on (the controller pushes the tool onto the surface while the
force reference ramps up over ``touch_time``), wipe the lanes, ramp the force down over
``release_time``, switch force control off and lift. When the surface is clean the operator
releases and lifts at once; when a plan ends with stains left it plans again for them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from scp_wbc.control.reference import ContactFrame, Reference
from scp_wbc.expert.planner import PlannerConfig, StrokePlan, plan_strokes
from scp_wbc.sim.stains import StainField, tool_footprint

_D = np.diag([1.0, -1.0, -1.0])  # surface frame (t_x, t_y, n) -> tool base (x, -y, -n)


@dataclass
class Move:
    """One segment of the plan on the surface chart (see module docstring)."""

    xy0: np.ndarray
    xy1: np.ndarray
    h0: float
    h1: float
    yaw0: float
    yaw1: float
    tilt0: float
    tilt1: float
    contact: bool
    force0: float
    force1: float
    duration: float
    stroke: int = -1
    kind: str = ""


@dataclass
class Trajectory:
    """A plan sampled at ``dt`` from ``t0`` (s): world references per sample."""

    t0: float
    dt: float
    pos: np.ndarray          # (N, 3)
    rot: np.ndarray          # (N, 3, 3)
    twist: np.ndarray        # (N, 6)
    accel: np.ndarray        # (N, 6)
    force: np.ndarray        # (N,) N (NaN outside contact)
    active: np.ndarray       # (N,) bool
    point: np.ndarray        # (N, 3) surface point under the reference
    normal: np.ndarray       # (N, 3)
    stroke: np.ndarray       # (N,) int
    kinds: list[str] = field(default_factory=list)
    moves: list[Move] = field(default_factory=list)
    move_start: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # first sample of each move

    def move_index(self, k: int) -> int:
        """Index of the move that sample ``k`` belongs to."""
        return int(np.searchsorted(self.move_start, k, side="right") - 1)

    @property
    def n(self) -> int:
        return len(self.pos)

    @property
    def t_end(self) -> float:
        return self.t0 + (self.n - 1) * self.dt

    def index(self, t: float) -> int:
        return int(np.clip(round((t - self.t0) / self.dt), 0, self.n - 1))


def _profile(n: int, duration: float, ramp: float) -> np.ndarray:
    """Progress u in [0, 1] over ``n`` samples: raised-cosine speed ramps of ``ramp`` s each end."""
    if n <= 1:
        return np.ones(max(n, 1))
    t = np.linspace(0.0, duration, n)
    tr = min(ramp, duration / 2)
    v = np.ones(n)
    if tr > 0:
        a = t < tr
        v[a] = 0.5 * (1 - np.cos(np.pi * t[a] / tr))
        b = t > duration - tr
        v[b] = 0.5 * (1 - np.cos(np.pi * (duration - t[b]) / tr))
    u = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]))])
    return u / u[-1] if u[-1] > 0 else np.linspace(0, 1, n)


def _smoothstep(u: np.ndarray) -> np.ndarray:
    return u * u * (3 - 2 * u)


def move_duration(length: float, speed: float, ramp: float, rotation: float = 0.0,
                  angular_speed: float = 1.5) -> float:
    """Duration (s) of a move of ``length`` m at cruise ``speed`` m/s with ``ramp`` s ramps,
    long enough to turn ``rotation`` rad at ``angular_speed`` rad/s."""
    t_lin = length / speed + ramp if length >= speed * ramp else 2 * np.sqrt(length * ramp / speed) + 1e-3
    t_rot = rotation / angular_speed + ramp if rotation > 0 else 0.0
    return float(max(t_lin, t_rot, 2e-3))


def sample_moves(moves: list[Move], surface: Any, t0: float, dt: float,
                 start_rot: np.ndarray | None = None, ramp: float = 0.3) -> Trajectory:
    """Sample ``moves`` every ``dt`` s (from ``t0``) into world references.

    ``start_rot`` (3x3): actual tool rotation at ``t0``; the first move blends from it to the
    chart orientation so the reference starts where the tool is.
    """
    xs, ys, hs, yaws, tilts, force, active, stroke, kinds = [], [], [], [], [], [], [], [], []
    first_n = 0
    starts = []
    count = 0
    for k, m in enumerate(moves):
        n = max(2, int(round(m.duration / dt)) + 1)
        u = _profile(n, m.duration, ramp)
        if k > 0:  # drop the duplicated first sample of later moves
            u = u[1:]
        starts.append(count)
        count += len(u)
        xy = m.xy0[None, :] + u[:, None] * (m.xy1 - m.xy0)[None, :]
        xs.append(xy[:, 0])
        ys.append(xy[:, 1])
        hs.append(m.h0 + u * (m.h1 - m.h0))
        yaws.append(m.yaw0 + u * (m.yaw1 - m.yaw0))
        tilts.append(m.tilt0 + u * (m.tilt1 - m.tilt0))
        lin = np.linspace(0, 1, len(u) + (0 if k == 0 else 1))[(0 if k == 0 else 1):]
        force.append(m.force0 + _smoothstep(lin) * (m.force1 - m.force0) if m.contact else np.full(len(u), np.nan))
        active.append(np.full(len(u), m.contact))
        stroke.append(np.full(len(u), m.stroke))
        kinds.extend([m.kind] * len(u))
        if k == 0:
            first_n = len(u)
    x, y, h = np.concatenate(xs), np.concatenate(ys), np.concatenate(hs)
    yaw, tilt = np.concatenate(yaws), np.concatenate(tilts)
    F = np.asarray(surface.frame(x, y), float).reshape(-1, 3, 3)
    n_w = F[:, :, 2]
    pt = np.asarray(surface.point(x, y), float).reshape(-1, 3)
    pos = pt + h[:, None] * n_w
    cz, sz = np.cos(yaw), np.sin(yaw)
    Rz = np.zeros((len(x), 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = cz, -sz, sz, cz, 1.0
    cx, sx = np.cos(tilt), np.sin(tilt)
    Rx = np.zeros((len(x), 3, 3))
    Rx[:, 0, 0], Rx[:, 1, 1], Rx[:, 1, 2], Rx[:, 2, 1], Rx[:, 2, 2] = 1.0, cx, -sx, sx, cx
    rot = F @ _D @ Rz @ Rx
    if start_rot is not None and first_n > 1:
        # blend the first move from the actual rotation: R = R_chart(u) exp((1 - s) log(R_chart(0)^T R_start))
        off = Rotation.from_matrix(rot[0].T @ np.asarray(start_rot, float)).as_rotvec()
        s = _profile(first_n, max(first_n - 1, 1) * dt, ramp)
        corr = Rotation.from_rotvec((1 - s)[:, None] * off[None, :]).as_matrix()
        rot[:first_n] = rot[:first_n] @ corr
    vel = np.gradient(pos, dt, axis=0) if len(pos) > 1 else np.zeros_like(pos)
    acc = np.gradient(vel, dt, axis=0) if len(pos) > 1 else np.zeros_like(pos)
    w = np.zeros_like(pos)
    if len(rot) > 1:
        rel = Rotation.from_matrix(rot[1:] @ np.transpose(rot[:-1], (0, 2, 1))).as_rotvec() / dt
        w[1:-1] = 0.5 * (rel[1:] + rel[:-1])
        w[0], w[-1] = rel[0], rel[-1]
    dw = np.gradient(w, dt, axis=0) if len(pos) > 1 else np.zeros_like(w)
    return Trajectory(t0, dt, pos, rot, np.hstack([vel, w]), np.hstack([acc, dw]), np.concatenate(force),
                      np.concatenate(active), pt, n_w, np.concatenate(stroke), kinds, list(moves),
                      np.asarray(starts, int))


@dataclass
class OperatorConfig:
    """Operator choreography: ``hover`` m above the surface where force control switches on,
    ``min_force`` N at the start/end of the force ramps, ``max_replans`` plans for stains left
    over, ``end_hold`` s kept still after the final lift, ``max_rewipes``: how often a sponge lane
    that still shows stain is wiped back and forth again at once (as a human would)."""

    planner: PlannerConfig = field(default_factory=PlannerConfig)
    hover: float = 0.008
    min_force: float = 2.0
    max_replans: int = 6
    end_hold: float = 0.2
    max_rewipes: int = 2


class ScriptedOperator:
    """Produces :class:`Reference` / :class:`ContactFrame` pairs for the controller, tick by tick.

    Args:
        task: the :class:`~scp_wbc.sim.task.TaskConfig` (tool, contact targets).
        surface: the ground-truth surface (world pose).
        stains: the episode's :class:`StainField` (the operator looks at it like a human would).
        rng: random source of the human-like choices.
        dt: control period, s.
        config: choreography and planner ranges.
    """

    def __init__(self, task: Any, surface: Any, stains: StainField, rng: np.random.Generator,
                 dt: float = 1e-3, config: OperatorConfig | None = None):
        self.task = task
        self.surface = surface
        self.stains = stains
        self.rng = rng
        self.dt = float(dt)
        self.config = config or OperatorConfig()
        self.tool_type = task.tool.type
        fp = tool_footprint(task.tool, stains.cell_size)
        self.footprint_half = (fp.half_x, fp.half_y)
        self.force_ref = float(task.contact.force_ref)
        self.tilt = np.deg2rad(float(task.contact.nominal_angle_deg)) if self.tool_type == "squeegee" else 0.0
        self.traj: Trajectory | None = None
        self.plan: StrokePlan | None = None
        self.n_plans = 0
        self.finishing = False
        self.finished = False
        self.comfort_yaw = 0.0
        self._stroke_base = 0
        self._cur_move = -1
        self._rewipes: dict[int, int] = {}

    # ------------------------------------------------------------------ chart helpers
    def chart_state(self, T: np.ndarray) -> tuple[np.ndarray, float, float]:
        """(local xy, height m, yaw rad) of a tool pose on the surface chart."""
        x, y, d = self.surface.project(T[:3, 3])
        x, y, d = float(np.asarray(x)), float(np.asarray(y)), float(np.asarray(d))
        F = np.asarray(self.surface.frame(x, y), float).reshape(3, 3)
        Rb = (F @ _D).T @ T[:3, :3]  # = Rz(yaw) Rx(tilt) ideally
        yaw = float(np.arctan2(Rb[1, 0], Rb[0, 0]))
        return np.array([x, y]), d, yaw

    def reset(self, tool_pose: np.ndarray, t: float) -> None:
        """Start an episode with the tool at ``tool_pose`` at time ``t`` (s); plans the first strokes."""
        _, _, self.comfort_yaw = self.chart_state(tool_pose)
        self.n_plans = 0
        self.finishing = False
        self.finished = False
        self._stroke_base = 0
        self._rewipes = {}
        self._replan(tool_pose, t)

    def _tilt_for(self, yaw: float, direction: np.ndarray) -> float:
        """Blade tilt sign so that the handle leans towards the stroke ``direction``."""
        if self.tilt == 0.0:
            return 0.0
        ey = np.array([-np.sin(yaw), -np.cos(yaw)])  # tool y in local chart coordinates
        return self.tilt if float(ey @ direction) >= 0 else -self.tilt

    def _replan(self, tool_pose: np.ndarray, t: float) -> None:
        c = self.config
        pc = c.planner
        xy, h, yaw = self.chart_state(tool_pose)
        self.plan = plan_strokes(self.stains.dirty, self.stains.xs, self.stains.ys, self.stains.cell_size,
                                 self.stains.size, self.footprint_half, self.tool_type, xy, self.comfort_yaw,
                                 pc, self.rng)
        self.n_plans += 1
        moves: list[Move] = []
        cur_xy, cur_h, cur_yaw = xy, max(h, 0.0), yaw
        _, _, cur_tilt = self._current_tilt(tool_pose)
        stroke = self._stroke_base
        for cl in self.plan.clusters:
            lift = cl.lift_height
            tilt = self._tilt_for(cl.yaw, cl.direction)
            yaw_target = cur_yaw + np.arctan2(np.sin(cl.yaw - cur_yaw), np.cos(cl.yaw - cur_yaw))
            for li, lane in enumerate(cl.lanes):
                need_air = li == 0 or cl.lift_between
                if need_air:
                    # fly over the lane start at lift height (rising first if in contact/low)
                    h_fly = max(lift, cur_h)
                    if cur_h < lift - 1e-6:
                        moves.append(self._free(cur_xy, cur_xy, cur_h, lift, cur_yaw, cur_yaw, cur_tilt, cur_tilt,
                                                pc.free_speed * 0.5, "lift"))
                        cur_h = lift
                    moves.append(self._free(cur_xy, lane.start, h_fly, lift, cur_yaw, yaw_target, cur_tilt, tilt,
                                            pc.free_speed, "transfer"))
                    moves.append(self._free(lane.start, lane.start, lift, c.hover, yaw_target, yaw_target, tilt,
                                            tilt, pc.free_speed * 0.4, "descend"))
                    moves.append(Move(lane.start, lane.start, c.hover, 0.0, yaw_target, yaw_target, tilt, tilt, True,
                                      c.min_force, self.force_ref, pc.touch_time, -1, "touch"))
                    cur_yaw, cur_tilt = yaw_target, tilt
                elif np.linalg.norm(lane.start - cur_xy) > 1e-6:
                    # slide in contact to the next lane (sponge)
                    L = float(np.linalg.norm(lane.start - cur_xy))
                    moves.append(Move(cur_xy, lane.start, 0.0, 0.0, cur_yaw, cur_yaw, cur_tilt, cur_tilt, True,
                                      self.force_ref, self.force_ref,
                                      move_duration(L, lane.speed, pc.ramp_time), stroke, "shift"))
                L = float(np.linalg.norm(lane.end - lane.start))
                moves.append(Move(lane.start, lane.end, 0.0, 0.0, cur_yaw, cur_yaw, cur_tilt, cur_tilt, True,
                                  self.force_ref, self.force_ref, move_duration(L, lane.speed, pc.ramp_time),
                                  stroke, "wipe"))
                stroke += 1
                cur_xy, cur_h = lane.end.copy(), 0.0
                if cl.lift_between or li == len(cl.lanes) - 1:
                    moves.extend(self._release_and_lift(cur_xy, cur_yaw, cur_tilt, lift))
                    cur_h = lift
        if not moves:  # nothing to wipe: hold
            moves.append(self._free(cur_xy, cur_xy, cur_h, cur_h, cur_yaw, cur_yaw, cur_tilt, cur_tilt,
                                    pc.free_speed, "hold", duration=c.end_hold))
        self._stroke_base = stroke
        self._set_traj(sample_moves(moves, self.surface, t, self.dt, start_rot=tool_pose[:3, :3], ramp=pc.ramp_time))

    def _set_traj(self, traj: Trajectory) -> None:
        self.traj = traj
        self._cur_move = -1

    def _lane_dirty(self, m: Move) -> bool:
        """Stain still visible in the swath of wipe move ``m``."""
        pts = self.stains.dirty_points()
        if len(pts) == 0:
            return False
        d = m.xy1 - m.xy0
        L = float(np.linalg.norm(d))
        if L < 1e-9:
            return False
        u = d / L
        rel = pts - m.xy0
        along = rel @ u
        across = rel @ np.array([-u[1], u[0]])
        hx, hy = self.footprint_half
        return bool(np.any((along >= -hy) & (along <= L + hy) & (np.abs(across) <= hx - self.stains.cell_size)))

    def _maybe_rewipe(self, t: float, tool_pose: np.ndarray) -> None:
        """At the end of a sponge lane that still shows stain: wipe it back and forth again."""
        traj = self.traj
        k = traj.index(t)
        mi = traj.move_index(k)
        if mi == self._cur_move:
            return
        prev, self._cur_move = self._cur_move, mi
        if prev < 0 or self.tool_type != "sponge" or not traj.moves:
            return
        m = traj.moves[prev]
        if m.kind != "wipe" or self._rewipes.get(m.stroke, 0) >= self.config.max_rewipes or not self._lane_dirty(m):
            return
        self._rewipes[m.stroke] = self._rewipes.get(m.stroke, 0) + 1
        back = Move(m.xy1, m.xy0, 0.0, 0.0, m.yaw1, m.yaw0, m.tilt1, m.tilt0, True, m.force1, m.force1,
                    m.duration, m.stroke, "rewipe")
        again = Move(m.xy0, m.xy1, 0.0, 0.0, m.yaw0, m.yaw1, m.tilt0, m.tilt1, True, m.force1, m.force1,
                     m.duration, m.stroke, "wipe")
        rest = traj.moves[mi:]
        self._set_traj(sample_moves([back, again, *rest], self.surface, t, self.dt, start_rot=None,
                                    ramp=self.config.planner.ramp_time))
        self._cur_move = 0

    def _current_tilt(self, T: np.ndarray) -> tuple[np.ndarray, float, float]:
        xy, _, yaw = self.chart_state(T)
        F = np.asarray(self.surface.frame(*xy), float).reshape(3, 3)
        Rb = (F @ _D).T @ T[:3, :3]
        Rx = np.array([[np.cos(-yaw), -np.sin(-yaw), 0], [np.sin(-yaw), np.cos(-yaw), 0], [0, 0, 1]]) @ Rb
        return xy, yaw, float(np.arctan2(Rx[2, 1], Rx[1, 1]))

    def _free(self, xy0, xy1, h0, h1, yaw0, yaw1, tilt0, tilt1, speed, kind, duration=None) -> Move:
        L = float(np.hypot(np.linalg.norm(np.asarray(xy1) - xy0), h1 - h0))
        rot = abs(yaw1 - yaw0) + abs(tilt1 - tilt0)
        dur = duration if duration is not None else move_duration(L, speed, self.config.planner.ramp_time, rot)
        return Move(np.asarray(xy0, float), np.asarray(xy1, float), float(h0), float(h1), float(yaw0), float(yaw1),
                    float(tilt0), float(tilt1), False, 0.0, 0.0, dur, -1, kind)

    def _release_and_lift(self, xy, yaw, tilt, lift) -> list[Move]:
        pc = self.config.planner
        return [Move(xy, xy, 0.0, 0.0, yaw, yaw, tilt, tilt, True, self.force_ref, self.config.min_force,
                     pc.release_time, -1, "release"),
                self._free(xy, xy, 0.0, lift, yaw, yaw, tilt, tilt, pc.free_speed * 0.5, "lift")]

    # ------------------------------------------------------------------ per tick
    def step(self, t: float, tool_pose: np.ndarray) -> tuple[Reference, ContactFrame | None]:
        """References for time ``t`` (s); ``tool_pose`` is the measured tool pose (world)."""
        traj = self.traj
        if self.stains.clean and not self.finishing:
            self._finish(t, tool_pose)
            traj = self.traj
        elif not self.finishing and t > traj.t_end:
            if self.n_plans <= self.config.max_replans:
                self._replan(tool_pose, t)
            else:
                self._finish(t, tool_pose)
            traj = self.traj
        if self.finishing and t >= traj.t_end:
            self.finished = True
        if not self.finishing:
            self._maybe_rewipe(t, tool_pose)
            traj = self.traj
        k = traj.index(t)
        T = np.eye(4)
        T[:3, :3] = traj.rot[k]
        T[:3, 3] = traj.pos[k]
        f = traj.force[k]
        ref = Reference(pose=T, twist=traj.twist[k].copy(), accel=traj.accel[k].copy(),
                        force_normal=None if np.isnan(f) else float(f))
        cf = ContactFrame(point=traj.point[k].copy(), normal=traj.normal[k].copy(), active=bool(traj.active[k]))
        return ref, cf

    def current_stroke(self, t: float) -> int:
        """Planned stroke (lane) id at time ``t``, -1 outside wiping lanes."""
        return int(self.traj.stroke[self.traj.index(t)]) if self.traj is not None else -1

    def contact_requested(self, t: float) -> bool:
        return bool(self.traj.active[self.traj.index(t)]) if self.traj is not None else False

    def _finish(self, t: float, tool_pose: np.ndarray) -> None:
        """Release (if in contact), lift and hold: the surface is clean or the operator gives up."""
        self.finishing = True
        traj = self.traj
        k = traj.index(t)
        in_contact = bool(traj.active[k])
        xy, h, yaw = self.chart_state(tool_pose)
        _, _, tilt = self._current_tilt(tool_pose)
        pc = self.config.planner
        lift = pc.lift_height[1]
        moves: list[Move] = []
        if in_contact:
            f0 = float(traj.force[k]) if np.isfinite(traj.force[k]) else self.force_ref
            moves.append(Move(xy, xy, 0.0, 0.0, yaw, yaw, tilt, tilt, True, f0, self.config.min_force,
                              pc.release_time, -1, "release"))
            h = 0.0
        moves.append(self._free(xy, xy, max(h, 0.0), max(lift, h), yaw, yaw, tilt, tilt, pc.free_speed * 0.5, "lift"))
        moves.append(self._free(xy, xy, max(lift, h), max(lift, h), yaw, yaw, tilt, tilt, pc.free_speed, "hold",
                                duration=self.config.end_hold))
        self._set_traj(sample_moves(moves, self.surface, t, self.dt, start_rot=tool_pose[:3, :3], ramp=pc.ramp_time))

    @property
    def done(self) -> bool:
        return self.finished
