"""The interface every execution method shares, and the trajectory segment it produces.

A method turns the policy's intents (16 future tool poses at 10 Hz, plus extra channels)
into 1 kHz controller references. The runner drives it as

``reset(obs0, robot_state)`` once, then for every inference
``segment = plan(intents, robot_state, t_active)`` (the segment takes over at ``t_active``,
simulated seconds) and every controller tick ``command = reference(t)``.

Frames: every pose is world <- tool (4x4), velocities are world-frame ``[v; w]``; time is
the episode's simulated time in s.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from scp_wbc import quaternion as qt


class MethodError(ValueError):
    """A method was given inputs it cannot execute (bad intents, missing surface model...)."""


@dataclass
class Intents:
    """One policy prediction, in world coordinates.

    ``times[i]`` is the simulated time (s) at which pose ``i`` should be reached; the policy's
    step is 0.1 s (10 Hz) and ``times[0]`` is one step after the observation. Extra channels
    (``None`` when the policy does not predict them): ``force`` normal force N, ``stiffness``
    normal stiffness N/m and ``target_offset`` virtual-target offset m (along the tool approach
    axis, into the surface) for ACP.
    """

    times: np.ndarray  # (N,) s
    positions: np.ndarray  # (N, 3) m, world
    quats: np.ndarray  # (N, 4) wxyz, world <- tool
    force: np.ndarray | None = None
    stiffness: np.ndarray | None = None
    target_offset: np.ndarray | None = None
    latency_s: float = 0.0  # wall time the policy took to produce it

    def __post_init__(self) -> None:
        self.times = np.asarray(self.times, dtype=float)
        self.positions = np.asarray(self.positions, dtype=float)
        self.quats = np.asarray(self.quats, dtype=float)
        n = self.times.shape[0]
        if n < 2 or self.positions.shape != (n, 3) or self.quats.shape != (n, 4):
            raise MethodError(f"intents: expected >= 2 poses with times (N,), positions (N,3), quats (N,4); got "
                              f"{self.times.shape}, {self.positions.shape}, {self.quats.shape}")
        if not (np.all(np.isfinite(self.positions)) and np.all(np.isfinite(self.quats))):
            raise MethodError("intents contain NaN or inf")
        if np.any(np.diff(self.times) <= 0):
            raise MethodError("intent times must increase")
        self.quats = qt.make_continuous(qt.normalize(self.quats))

    def __len__(self) -> int:
        return int(self.times.shape[0])


@dataclass
class RobotState:
    """What a method may read of the robot when planning (measured, world frame)."""

    q: np.ndarray
    dq: np.ndarray
    tool_pose: np.ndarray  # (4,4)
    tool_twist: np.ndarray  # (6,) [v; w]
    force_normal: float = 0.0  # estimated normal force, N
    contact_points: np.ndarray | None = None  # (k,3) recent contact points (estimated), world


@dataclass
class Command:
    """What the controller gets at one tick.

    ``mode`` is ``"qp"`` (task-space QP) or ``"impedance"`` (Cartesian impedance law). In
    impedance mode ``stiffness`` (6,) [N/m x3, N m/rad x3] is expressed in the frame whose
    rotation is ``stiffness_frame`` (world <- frame) and ``virtual_target`` (4,4) is the pose
    the spring pulls to.
    """

    pose: np.ndarray  # (4,4)
    twist: np.ndarray  # (6,)
    accel: np.ndarray  # (6,)
    force_normal: float | None = None
    contact_point: np.ndarray | None = None
    contact_normal: np.ndarray | None = None  # (3,) free side
    contact_active: bool = False
    mode: str = "qp"
    stiffness: np.ndarray | None = None
    stiffness_frame: np.ndarray | None = None
    virtual_target: np.ndarray | None = None


@dataclass
class Segment:
    """A dense reference trajectory sampled at the controller period.

    Sample ``k`` is at ``t0 + k * dt``; before ``t0`` the first sample holds, after the last
    the last sample holds with zero velocity and acceleration.
    """

    t0: float
    dt: float
    positions: np.ndarray  # (K,3)
    quats: np.ndarray  # (K,4)
    velocities: np.ndarray  # (K,3)
    omegas: np.ndarray  # (K,3)
    accels: np.ndarray  # (K,3)
    alphas: np.ndarray  # (K,3)
    force: np.ndarray | None = None  # (K,) N, NaN where no force regulation
    normals: np.ndarray | None = None  # (K,3) surface normal (free side) at the reference
    surface_points: np.ndarray | None = None  # (K,3) surface point under the reference (else the reference)
    contact: np.ndarray | None = None  # (K,) bool, reference on the surface
    stiffness: np.ndarray | None = None  # (K,6) impedance stiffness in the tool frame
    virtual_targets: np.ndarray | None = None  # (K,3) world
    # diagnostics for logs and the viewer
    intents: Intents | None = None
    mapped_positions: np.ndarray | None = None  # (N,3) intents mapped on the surface model
    info: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    @property
    def t_end(self) -> float:
        return self.t0 + (len(self) - 1) * self.dt

    def index(self, t: float) -> int:
        return int(min(max(round((t - self.t0) / self.dt), 0), len(self) - 1))

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(position, quaternion, linear velocity, angular velocity) of the reference at ``t``."""
        k = self.index(t)
        moving = self.t0 - 0.5 * self.dt <= t <= self.t_end + 0.5 * self.dt
        v = self.velocities[k] if moving else np.zeros(3)
        w = self.omegas[k] if moving else np.zeros(3)
        return self.positions[k].copy(), self.quats[k].copy(), v.copy(), w.copy()

    @property
    def _contact_points(self) -> np.ndarray:
        """(K,3) the contact frame's points: the surface under the reference, else the reference."""
        return self.positions if self.surface_points is None else self.surface_points

    def command(self, t: float) -> Command:
        k = self.index(t)
        moving = self.t0 - 0.5 * self.dt <= t <= self.t_end + 0.5 * self.dt
        pose = pose_matrix(self.positions[k], self.quats[k])
        twist = np.concatenate([self.velocities[k], self.omegas[k]]) if moving else np.zeros(6)
        accel = np.concatenate([self.accels[k], self.alphas[k]]) if moving else np.zeros(6)
        f = None
        if self.force is not None and np.isfinite(self.force[k]):
            f = float(self.force[k])
        active = bool(self.contact[k]) if self.contact is not None else False
        normal = self.normals[k].copy() if self.normals is not None else None
        cmd = Command(pose=pose, twist=twist, accel=accel, force_normal=f,
                      contact_point=None if normal is None else self._contact_points[k].copy(),
                      contact_normal=normal, contact_active=active)
        if self.stiffness is not None:
            cmd.mode = "impedance"
            cmd.stiffness = self.stiffness[k].copy()
            cmd.stiffness_frame = pose[:3, :3].copy()
            vt = pose.copy()
            if self.virtual_targets is not None:
                vt[:3, 3] = self.virtual_targets[k]
            cmd.virtual_target = vt
        return cmd


def pose_matrix(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from position (3,) and wxyz quaternion (4,)."""
    T = np.eye(4)
    T[:3, :3] = qt.quat_to_matrix(q)
    T[:3, 3] = p
    return T


def hold_segment(pose: np.ndarray, t0: float, dt: float) -> Segment:
    """A one-sample segment holding ``pose`` (used before the first inference)."""
    p = pose[:3, 3][None].astype(float)
    q = qt.quat_from_matrix(pose[:3, :3])[None]
    z = np.zeros((1, 3))
    return Segment(t0=t0, dt=dt, positions=p, quats=q, velocities=z, omegas=z.copy(), accels=z.copy(),
                   alphas=z.copy())


def interpolate_waypoints(times: np.ndarray, positions: np.ndarray, quats: np.ndarray, t0: float,
                          dt: float) -> Segment:
    """Piecewise-linear positions and slerp orientations through waypoints, sampled every ``dt``.

    Velocities are the per-piece constant rates; accelerations are zero (none is fed forward).
    Samples run from ``t0`` to ``times[-1]``.
    """
    times = np.asarray(times, float)
    quats = qt.make_continuous(qt.normalize(np.asarray(quats, float)))
    n = max(int(np.floor((times[-1] - t0) / dt + 1e-9)) + 1, 1)
    ts = t0 + dt * np.arange(n)
    j = np.clip(np.searchsorted(times, ts, side="right") - 1, 0, len(times) - 2)
    span = times[j + 1] - times[j]
    s = np.clip((ts - times[j]) / span, 0.0, 1.0)
    pos = positions[j] + s[:, None] * (positions[j + 1] - positions[j])
    vel = (positions[j + 1] - positions[j]) / span[:, None]
    quat = qt.slerp(quats[j], quats[j + 1], s)
    rel = qt.canonical(qt.mul(quats[j + 1], qt.conj(quats[j])))
    omega = 2.0 * qt.log(rel) / span[:, None]
    z = np.zeros_like(pos)
    return Segment(t0=float(t0), dt=dt, positions=pos, quats=quat, velocities=vel, omegas=omega,
                   accels=z, alphas=z.copy())


class Method(abc.ABC):
    """Policy intents -> controller references. Subclasses differ only in execution."""

    #: registry name
    name: str = "method"
    #: whether the method needs the learned policy (the expert does not)
    uses_policy: bool = True

    def __init__(self, dt: float = 1e-3) -> None:
        self.dt = dt
        self._segments: list[Segment] = []

    # -- runner interface -------------------------------------------------------------
    def reset(self, obs0: dict[str, Any] | None, robot_state: RobotState, t: float = 0.0) -> None:
        """Start an episode: hold the current tool pose until the first segment."""
        self._segments = [hold_segment(robot_state.tool_pose, t, self.dt)]

    @abc.abstractmethod
    def plan(self, intents: Intents, robot_state: RobotState, t: float) -> Segment:
        """Build the segment that takes over at simulated time ``t`` (s) from ``intents``.

        The segment is queued; :meth:`reference` switches to it at ``t``.
        """

    def reference(self, t: float) -> Command:
        """Controller command at simulated time ``t`` (s)."""
        seg = self.active_segment(t)
        return seg.command(t)

    def observed_tool_pose(self, pose: np.ndarray) -> np.ndarray:
        """The measured tool pose (4, 4, world) as the policy is to observe it (as measured here)."""
        return pose

    def controller_overrides(self) -> dict[str, Any]:
        """Changes to the task's controller block for this method (nested dict, e.g. force off)."""
        return {}

    # -- helpers ----------------------------------------------------------------------
    def queue(self, segment: Segment) -> Segment:
        # keep at most the active one and the queued ones
        self._segments = [s for s in self._segments if s.t0 < segment.t0] + [segment]
        if len(self._segments) > 3:
            self._segments = self._segments[-3:]
        return segment

    def active_segment(self, t: float) -> Segment:
        active = self._segments[0]
        for s in self._segments:
            if s.t0 <= t + 1e-12:
                active = s
        return active

    def reference_state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(p, q, v, w) the current reference will have at ``t``: where a new segment starts."""
        return self.active_segment(t).state(t)

    @property
    def segments(self) -> list[Segment]:
        return list(self._segments)
