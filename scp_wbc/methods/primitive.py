"""Movement-primitive execution shared by SCP and MDP: waypoints -> PoseDMP -> 1 kHz segment.

The segment's shape is learned from the waypoints (AL-DMP + Geo-DMP on one arc-length phase,
:class:`scp_wbc.dmp.PoseDMP`); it starts from the running reference's state at the take-over
time (position, orientation, velocity, angular velocity), so consecutive segments join with
continuous pose and velocity. Timing law (``timing: intents``, default): the arc length
reached at each waypoint's time follows the waypoints' own progress (monotone cubic
interpolation of their cumulative chord length against time, so touch-downs, pauses and speed
changes keep their timing), blended from the current path speed over ``blend_time`` s and
capped at ``max_speed``; ``timing: constant`` traverses the path at the mean speed instead. A
path too short for an arc-length phase (the policy asks to stay) gives a hold-and-rotate
segment by slerp instead. Both kinds turn at most ``max_angular_speed``: the DMP segment by
lowering the path speed where the orientation turns fast per metre of path
(:meth:`scp_wbc.dmp.PoseDMP.plan`), the hold by stretching the waypoints' times. With the bend
limit ``max_accel`` set (off by default), the DMP segment also keeps the bend term of its world
acceleration under it: it slows down where the path turns sharply, and a segment whose path
turns back against the running velocity (a stroke reversal at a hand-over) starts with a slower
phase so that it carries on along that velocity and turns over a longer distance.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scp_wbc import quaternion as qt
from scp_wbc.methods.base import Segment, interpolate_waypoints


@dataclass
class PrimitiveConfig:
    """Execution settings of the DMP segment (gains in ``dmp``, see :class:`scp_wbc.dmp.DMPConfig`)."""

    timing: str = "intents"  # "intents" | "constant"
    max_speed: float = 0.4  # m/s
    blend_time: float = 0.15  # s
    min_length: float = 2e-3  # m: shorter paths are held (slerp only)
    max_angular_speed: float | None = 1.5  # rad/s; None: the waypoints' rate, however fast
    max_path_accel: float = 1.0  # m/s^2: deceleration towards a lowered path speed
    max_accel: float | None = None  # m/s^2: bend limit on the world acceleration (e.g. 3.0); None: off
    dmp: dict = field(default_factory=lambda: {"alpha_z": 25.0, "alpha_x": 4.0, "n_basis": 15, "n_steps": 100,
                                               "min_radius": 0.01})

    def validate(self, source: str) -> None:
        from scp_wbc.config import ConfigError, check_range

        if self.timing not in ("intents", "constant"):
            raise ConfigError(f"{source}: key 'primitive.timing': expected 'intents' or 'constant', got {self.timing!r}")
        for key in ("max_speed", "max_path_accel", "max_angular_speed", "max_accel"):
            value = getattr(self, key)
            if value is not None:
                check_range(source, f"primitive.{key}", value, 1e-6, None)
        check_range(source, "primitive.blend_time", self.blend_time, 0.0, None)
        check_range(source, "primitive.min_length", self.min_length, 0.0, None)


#: Revision of :class:`PrimitiveConfig`'s defaults. An evaluation recorded under an earlier one
#: (its ``spec.json``) runs again with :func:`primitive_defaults_options`.
PRIMITIVE_DEFAULTS = 4
_DEFAULTS_OPTIONS: dict[int, tuple[str, ...]] = {1: ("primitive.max_accel=null",), 2: ("primitive.max_accel=3.0",),
                                                3: ("primitive.max_accel=null",), 4: ()}
#: the methods that execute intents through a :class:`PrimitiveConfig` (key ``primitive``)
PRIMITIVE_METHODS = ("scp", "mdp")


def primitive_defaults_options(revision: int, method: str) -> list[str]:
    """The ``KEY=VALUE`` method options that turn today's primitive defaults into those of
    ``revision`` for ``method``: 1, before the bend limit ``max_accel`` existed (off); 2, the bend
    limit on at 3 m/s^2 by default; 3, off everywhere (no task file set it); 4, today's: off unless
    the task file's ``scp.primitive`` (the whiteboard's: 4.5 m/s^2) or an option sets it. Methods
    without a primitive get none.

    Raises:
        ValueError: an unknown revision.
    """
    if revision not in _DEFAULTS_OPTIONS:
        raise ValueError(f"primitive defaults revision {revision!r} is unknown; known: "
                         f"{', '.join(map(str, sorted(_DEFAULTS_OPTIONS)))}")
    return list(_DEFAULTS_OPTIONS[revision]) if method in PRIMITIVE_METHODS else []


def dmp_segment(times: np.ndarray, positions: np.ndarray, quats: np.ndarray, t0: float,
                start: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], dt: float,
                config: PrimitiveConfig | None = None) -> Segment:
    """A segment from ``t0`` through the waypoints (``times`` > t0) learned by a PoseDMP.

    Args:
        times: (N,) s absolute times of the waypoints. positions (N,3) m, quats (N,4) wxyz: world.
        t0: take-over time, s. start: (p, q, v, w) of the reference at ``t0``.
        dt: controller period, s.
    """
    from scp_wbc.dmp import DMPConfig, DMPError, PathSpeedProfile, PoseDMP, PoseState

    cfg = config or PrimitiveConfig()
    p0, q0, v0, w0 = (np.asarray(a, float) for a in start)
    quats = qt.make_continuous(qt.normalize(np.asarray(quats, float)), reference=q0)
    duration = float(times[-1] - t0)
    chord = float(np.sum(np.linalg.norm(np.diff(np.vstack([p0, positions]), axis=0), axis=1)))
    if duration <= dt or chord < cfg.min_length or len(positions) < 2:
        return _hold(times, positions, quats, t0, p0, q0, dt, cfg.max_angular_speed)
    # the path is learned from the start pose on: a DMP started away from its learned start
    # closes the gap within the phase, i.e. over the (possibly millimetre-short) arc length
    # of the waypoints, which is a fast excursion in Cartesian space
    path_p = np.vstack([p0, positions])
    path_q = np.vstack([q0, quats])
    try:
        dmp = PoseDMP(DMPConfig(**cfg.dmp), min_length=cfg.min_length).fit(path_p, path_q)
    except DMPError:
        return _hold(times, positions, quats, t0, p0, q0, dt, cfg.max_angular_speed)
    L = dmp.length
    s_dot0 = min(float(np.linalg.norm(v0)), cfg.max_speed)
    blend = min(cfg.blend_time, duration / 2)
    if cfg.timing == "constant":
        speed = min(L / duration, cfg.max_speed)
        profile = PathSpeedProfile.constant(speed, duration, rate=1.0 / dt, start_speed=s_dot0, blend_time=blend)
        s, ds, dds = profile.s, profile.ds, profile.dds
        tt = profile.t
    else:
        tt, s, ds, dds = intent_timing(np.concatenate([[t0], times]), path_p, t0, dt, L, s_dot0, blend,
                                       cfg.max_speed)
    # never run past the end of the learned path (sigma <= 1)
    end = s >= L
    profile = PathSpeedProfile(tt, np.minimum(s, L), np.where(end, 0.0, ds), np.where(end, 0.0, dds))
    traj = dmp.plan(profile, PoseState(p0, q0, v0, w0), cfg.max_angular_speed, cfg.max_path_accel,
                    cfg.max_accel)
    seg = Segment(t0=float(t0), dt=dt, positions=traj.position, quats=traj.quat, velocities=traj.velocity,
                  omegas=traj.angular_velocity, accels=traj.acceleration, alphas=traj.angular_acceleration)
    seg.info["dmp_length"] = L
    seg.info["mean_speed"] = float(profile.s[-1] / max(profile.t[-1], dt))
    return seg


def intent_timing(times: np.ndarray, positions: np.ndarray, t0: float, dt: float, length: float,
                  start_speed: float, blend: float, max_speed: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Timing law s(t) (m along the learned path) following the waypoints' progress.

    Knots: ``(t0, 0)`` and ``(times[i], c_i L / c_N)`` with ``c_i`` the cumulative chord length
    of the waypoints (the first waypoint's own time is merged into the start); monotone cubic
    (PCHIP) speed, blended from ``start_speed`` over ``blend`` s by a quintic smoothstep,
    clipped to ``[0, max_speed]`` and integrated at ``dt``. Returns ``(t, s, ds, dds)`` with
    ``t`` from 0 (relative to ``t0``).
    """
    from scipy.interpolate import PchipInterpolator

    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))])
    total = chord[-1] if chord[-1] > 0 else 1.0
    tk = np.concatenate([[0.0], times[1:] - t0])
    sk = np.concatenate([[0.0], chord[1:] * (length / total)])
    keep = np.concatenate([[True], np.diff(tk) > 1e-9])
    spline = PchipInterpolator(tk[keep], sk[keep])
    n = int(round(tk[-1] / dt)) + 1
    t = dt * np.arange(n)
    ds_p = np.clip(spline.derivative()(t), 0.0, None)
    x = np.clip(t / max(blend, 1e-9), 0.0, 1.0)
    w = x**3 * (10 - 15 * x + 6 * x**2)
    ds = np.clip(w * ds_p + (1 - w) * start_speed, 0.0, max_speed)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (ds[1:] + ds[:-1]) * dt)])
    dds = np.gradient(ds, dt) if n > 1 else np.zeros(n)
    return t, s, ds, dds


def _hold(times, positions, quats, t0, p0, q0, dt, max_angular_speed: float | None = None) -> Segment:
    """Stay at ``p0`` while turning to the waypoints' orientations (slerp), each turn taking at
    least ``angle / max_angular_speed`` s (later waypoints are delayed accordingly)."""
    tt = np.concatenate([[t0], times[times > t0 + dt]]) if np.any(times > t0 + dt) else np.array([t0, t0 + 0.1])
    qq = qt.make_continuous(np.concatenate([q0[None], quats[-(len(tt) - 1):]]), reference=q0)
    if max_angular_speed is not None and len(tt) > 1:
        need = qt.distance(qq[:-1], qq[1:]) / max_angular_speed
        tt = t0 + np.concatenate([[0.0], np.cumsum(np.maximum(np.diff(tt), need))])
    pp = np.repeat(p0[None], len(tt), axis=0)
    seg = interpolate_waypoints(tt, pp, qq, t0, dt)
    seg.info["hold"] = True
    return seg
