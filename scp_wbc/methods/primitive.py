"""Movement-primitive execution shared by SCP and MDP: waypoints -> PoseDMP -> 1 kHz segment.

The segment's shape is learned from the waypoints (AL-DMP + Geo-DMP on one arc-length phase,
:class:`scp_wbc.dmp.PoseDMP`); it starts from the running reference's state at the take-over
time (position, orientation, velocity, angular velocity), so consecutive segments join with
continuous pose and velocity. Timing law: the path is traversed at the waypoints' mean speed
``L / (t_last - t0)`` (capped at ``max_speed``), reached from the current path speed by a
quintic blend over ``blend_time`` s. A path too short for an arc-length phase (the policy
asks to stay) gives a hold-and-rotate segment by slerp instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scp_wbc import quaternion as qt
from scp_wbc.methods.base import Segment, interpolate_waypoints


@dataclass
class PrimitiveConfig:
    """Execution settings of the DMP segment (gains in ``dmp``, see :class:`scp_wbc.dmp.DMPConfig`)."""

    max_speed: float = 0.4  # m/s
    blend_time: float = 0.15  # s
    min_length: float = 2e-3  # m: shorter paths are held (slerp only)
    dmp: dict = field(default_factory=lambda: {"alpha_z": 25.0, "alpha_x": 4.0, "n_basis": 15, "n_steps": 100})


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
        return _hold(times, positions, quats, t0, p0, q0, dt)
    try:
        dmp = PoseDMP(DMPConfig(**cfg.dmp), min_length=cfg.min_length).fit(positions, quats)
    except DMPError:
        return _hold(times, positions, quats, t0, p0, q0, dt)
    L = dmp.length
    speed = min(L / duration, cfg.max_speed)
    s_dot0 = float(np.linalg.norm(v0))
    # start speed along the path: the current speed, capped so the blend does not overshoot
    s_dot0 = min(s_dot0, max(cfg.max_speed, speed))
    profile = PathSpeedProfile.constant(speed, duration, rate=1.0 / dt, start_speed=s_dot0,
                                        blend_time=min(cfg.blend_time, duration / 2))
    # never run past the end of the learned path (sigma <= 1)
    s = np.minimum(profile.s, L)
    ds = np.where(profile.s >= L, 0.0, profile.ds)
    dds = np.where(profile.s >= L, 0.0, profile.dds)
    profile = PathSpeedProfile(profile.t, s, ds, dds)
    traj = dmp.plan(profile, PoseState(p0, q0, v0, w0))
    seg = Segment(t0=float(t0), dt=dt, positions=traj.position, quats=traj.quat, velocities=traj.velocity,
                  omegas=traj.angular_velocity, accels=traj.acceleration, alphas=traj.angular_acceleration)
    seg.info["dmp_length"] = L
    seg.info["speed"] = speed
    return seg


def _hold(times, positions, quats, t0, p0, q0, dt) -> Segment:
    """Stay at ``p0`` while turning to the waypoints' orientations (slerp)."""
    tt = np.concatenate([[t0], times[times > t0 + dt]]) if np.any(times > t0 + dt) else np.array([t0, t0 + 0.1])
    qq = np.concatenate([q0[None], quats[-(len(tt) - 1):]])
    pp = np.repeat(p0[None], len(tt), axis=0)
    seg = interpolate_waypoints(tt, pp, qq, t0, dt)
    seg.info["hold"] = True
    return seg
