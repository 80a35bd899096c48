"""Synchronised pose DMP: AL-DMP (position) and Geo-DMP (orientation) on one phase.

Phase coupling. Both systems are integrated on the same normalised phase ``sigma = s / L``
(s: arc length of the position path, L its total), ``x = exp(-alpha_x sigma)``. The Geo-DMP's
geodesic phase ``g / L_g`` of eq. (phase) is tied to it sample by sample: the demonstration's
orientation q_n is learned at the phase value ``s_n / L`` of its own position sample, i.e. the
geodesic phase is re-parameterised by arc length. Position and orientation therefore stay in
spatial correspondence whatever the execution speed, and both share one timing law s(t)
(``omega = eta * (ds/dt) / L``). A segment whose path is shorter than ``min_length`` cannot
define an arc-length phase and raises :class:`DMPError`.

Start from the current state. ``plan(start, profile)`` starts the position system at
``y0 = p``, ``dy0 = L v / ds(0)`` and the orientation at ``q0 = q``, ``eta0 = L omega / ds(0)``,
so with a profile whose ``ds(0)`` equals the current path speed ``|v|`` the reference's velocity
at t = 0 equals the start state's. The angular velocity is not tied to the path speed: eta0
uses ``max(ds(0), mean path speed)`` instead of ``ds(0)``, so that a segment that starts slowly
and speeds up does not multiply the start's angular velocity by its rising phase rate; at
t = 0 the reference turns at ``omega ds(0) / max(ds(0), mean)``, at most ``omega``.
With ``ds(0) = 0`` (start at rest) the learned start slopes are used, and v = omega = 0.

Segment hand-over (paper Fig. 3). A segment is planned over the whole intent horizon but
executed only for its execution window ``[0, t_switch]`` (T_a policy steps). The next intents
are mapped and the next segment fitted while the current one still runs (before ``t_switch``;
the fit needs no future state), starting from the current plan's reference state at
``t_switch`` (:meth:`PoseTrajectory.state_at`), with the
timing law starting at that state's path speed. At ``t_switch`` pose, velocity and angular
velocity are continuous by construction; :func:`splice` optionally cross-fades old and new
plans over ``blend`` seconds (quintic smoothstep, slerp for orientation) so that the
acceleration is continuous as well.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scp_wbc import quaternion as Q
from scp_wbc.dmp.arc_length import ArcLengthDMP, arc_length_grid, check_points, sample_in_time
from scp_wbc.dmp.geodesic import GeodesicQuaternionDMP, sample_quat_in_time
from scp_wbc.dmp.phase import DMPConfig, DMPError
from scp_wbc.dmp.profile import PathSpeedProfile, braking_limit


@dataclass
class PoseState:
    """Tool state in the world: position (3,) m, quat (4,) (w, x, y, z), velocity (3,) m/s,
    angular velocity (3,) rad/s."""

    position: np.ndarray
    quat: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray

    @property
    def speed(self) -> float:
        return float(np.linalg.norm(self.velocity))


@dataclass
class PoseTrajectory:
    """A reference sampled at the controller rate: t (T,), position (T,3), quat (T,4),
    velocity (T,3), angular_velocity (T,3), acceleration (T,3), angular_acceleration (T,3),
    all world frame; ``saturated`` if the timing law ran past the DMP's ``max_phase``."""

    t: np.ndarray
    position: np.ndarray
    quat: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    acceleration: np.ndarray
    angular_acceleration: np.ndarray
    saturated: bool = False

    def __len__(self) -> int:
        return len(self.t)

    @property
    def twist(self) -> np.ndarray:
        """(T, 6) [v; omega] world."""
        return np.concatenate([self.velocity, self.angular_velocity], axis=1)

    @property
    def accel(self) -> np.ndarray:
        """(T, 6) [a; alpha] world."""
        return np.concatenate([self.acceleration, self.angular_acceleration], axis=1)

    def pose(self, k: int) -> np.ndarray:
        """4x4 world pose of sample k."""
        T = np.eye(4)
        T[:3, :3] = Q.quat_to_matrix(self.quat[k])
        T[:3, 3] = self.position[k]
        return T

    def poses(self) -> np.ndarray:
        """(T, 4, 4) world poses."""
        T = np.tile(np.eye(4), (len(self.t), 1, 1))
        T[:, :3, :3] = Q.quat_to_matrix(self.quat)
        T[:, :3, 3] = self.position
        return T

    def index_at(self, t: float) -> int:
        """Index of the last sample at or before time ``t``."""
        return int(np.clip(np.searchsorted(self.t, t + 1e-12, side="right") - 1, 0, len(self.t) - 1))

    def state_at(self, t: float) -> PoseState:
        """Reference state at the sample nearest before ``t``."""
        k = self.index_at(t)
        return PoseState(self.position[k].copy(), self.quat[k].copy(), self.velocity[k].copy(),
                         self.angular_velocity[k].copy())

    def slice(self, t0: float, t1: float) -> "PoseTrajectory":
        """Samples with ``t0 <= t <= t1``."""
        m = (self.t >= t0 - 1e-12) & (self.t <= t1 + 1e-12)
        return PoseTrajectory(self.t[m], self.position[m], self.quat[m], self.velocity[m],
                              self.angular_velocity[m], self.acceleration[m], self.angular_acceleration[m],
                              self.saturated)


class PoseDMP:
    """AL-DMP + Geo-DMP on one arc-length phase (see the module docstring)."""

    def __init__(self, config: DMPConfig | None = None, min_length: float = 1e-4):
        self.config = config or DMPConfig()
        self.config.validate("DMPConfig")
        self.position = ArcLengthDMP(self.config)
        self.orientation = GeodesicQuaternionDMP(self.config)
        self.min_length = float(min_length)

    @property
    def length(self) -> float:
        """Arc length L (m) of the learned path."""
        return self.position.length

    def fit(self, positions: np.ndarray, quats: np.ndarray) -> "PoseDMP":
        """Learn from a segment of N >= 2 poses: positions (N, 3) world m, quats (N, 4) (normalised)."""
        p = check_points(positions, "positions")
        q = np.asarray(quats, float)
        if q.shape != (len(p), 4):
            raise DMPError(f"quats: expected shape ({len(p)}, 4) matching the positions, got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise DMPError("quats: contains NaN or inf")
        try:
            qn = Q.make_continuous(Q.normalize(q))
        except Q.QuaternionError as exc:
            raise DMPError(f"quats: {exc}") from exc
        n = self.config.n_steps
        # orientation as rotation vectors relative to the first sample, splined with the
        # positions over the same chord parameter and read at the same arc-length grid points
        rel = Q.quat_to_rotvec(Q.mul(qn, Q.conj(qn[0])))
        L, y, dy, ddy, r = arc_length_grid(p, n, self.min_length, extra=rel, min_radius=self.config.min_radius)
        self.position.fit_grid(L, y, dy, ddy)
        qg = Q.mul(Q.quat_from_rotvec(r), qn[0])
        self.orientation.fit_grid(qg, float(np.sum(Q.distance(qg[:-1], qg[1:]))))
        return self

    def plan(self, profile: PathSpeedProfile, start: PoseState | None = None,
             max_angular_speed: float | None = None, max_path_accel: float = 1.0,
             max_accel: float | None = None) -> PoseTrajectory:
        """Roll out both systems on one phase and sample them with ``profile`` (s in m along the path).

        ``start``: the robot's current state (default: the demonstration's first pose at rest or
        at the profile's start speed along the learned tangent).
        ``max_angular_speed`` (rad/s): where the orientation turns fast per metre of path
        (many rad/m, e.g. a turn over a millimetre of travel), the path speed is
        lowered so that ``|omega| <= max_angular_speed``, with path accelerations of at most
        ``max_path_accel`` m/s^2 towards the lowered speed (:meth:`PathSpeedProfile.limited`).
        ``max_accel`` (m/s^2, world; the bend limit): where the position path bends sharply (a
        stroke reversal, a start whose velocity points away from the path), the path speed is
        lowered so that the path's bend term ``|d2y/dsigma2| (ds/dt / L)^2`` stays under it
        (:meth:`_limits`, which also keeps the world speed near the profile's fastest and the
        world tangential acceleration under ``max_path_accel`` while a mismatched start decays);
        when even the start speed is too fast for the bend right after the start, the phase
        starts slower (:meth:`start_rate`): ``dy0 = L v / ds(0)`` grows, the path first carries
        on along the start velocity and turns over a longer distance, and the velocity at t = 0
        is still ``v``. A bend too close to slow down for in time is taken above the limit
        rather than with a jump in speed. Position and orientation stay in correspondence; a
        limited plan covers less path.
        """
        if self.position.weights is None:
            raise DMPError("PoseDMP: fit() must be called before plan()")
        for name, value in (("max_angular_speed", max_angular_speed), ("max_accel", max_accel)):
            if value is not None and not value > 0.0:
                raise DMPError(f"{name} must be > 0 or None, got {value}")
        L = self.length
        ds0 = float(profile.ds[0])
        y0 = v0 = q0 = eta0 = None
        if start is not None:
            y0 = np.asarray(start.position, float)
            v0 = np.asarray(start.velocity, float)
            q0 = Q.normalize(start.quat)
            if ds0 > 1e-9:
                # omega is not tied to the path speed: measured at a slow start, eta0 would be
                # multiplied by the faster phase rate later on (a spin-up); it is measured at
                # the mean path speed instead when that is faster
                ds_mean = float(profile.s[-1]) / max(float(profile.t[-1] - profile.t[0]), 1e-9)
                eta0 = L * np.asarray(start.angular_velocity, float) / max(ds0, ds_mean)
        sigma_max = float(profile.s[-1]) / L
        qpath = self.orientation.rollout_phase(sigma_max, q0, eta0)
        h = L * float(qpath.sigma[1] - qpath.sigma[0])  # path grid step, m
        caps = []
        if max_angular_speed is not None:
            # omega = eta dsigma/dt = (|eta| / L) ds/dt along the grid
            rate = np.linalg.norm(qpath.dy, axis=1) / L
            rate = np.maximum(rate, np.concatenate([rate[1:], rate[-1:]]))  # eta is linear in between
            caps.append(max_angular_speed / np.maximum(rate, 1e-12))
        accel: float | np.ndarray = max_path_accel
        if max_accel is not None:
            moving = v0 is not None and ds0 > 1e-9
            if moving:
                ds0 = self.start_rate(ds0, y0, v0, sigma_max, max_accel, max_path_accel)
            cap, accel = self._limits(sigma_max, y0, self._dy0(v0, ds0), max_accel, max_path_accel,
                                      float(np.max(profile.ds)))
            if moving:
                # from the start speed on: never forced to slow down faster than the profile may
                # (a bend too close to slow for in time is taken above the limit rather than with
                # a jump in speed at the start)
                brake = ds0**2 - 2.0 * h * np.concatenate([[0.0], np.cumsum(accel)])
                cap = np.maximum(cap, np.sqrt(np.maximum(brake, 0.0)))
                cap[0] = ds0
            caps.append(cap)
        if caps:
            n = min(len(c) for c in caps)
            accel = accel if np.ndim(accel) == 0 else np.asarray(accel)[: max(n - 1, 1)]
            profile = profile.limited(np.min(np.stack([c[:n] for c in caps]), axis=0), h, accel)
            sigma_max = float(profile.s[-1]) / L
        ppath = self.position.rollout_phase(sigma_max, y0, self._dy0(v0, ds0))
        pos, vel, acc = sample_in_time(ppath, profile)
        quat, omega, alpha = sample_quat_in_time(qpath, profile.s / L, profile.ds / L, profile.dds / L)
        return PoseTrajectory(profile.t.copy(), pos, quat, vel, omega, acc, alpha,
                              ppath.saturated)

    def _dy0(self, v0: np.ndarray | None, ds0: float) -> np.ndarray | None:
        """Start slope dy/dsigma (m) that gives the world velocity ``v0`` at path speed ``ds0``."""
        return None if v0 is None or ds0 <= 1e-9 else self.length * v0 / ds0

    def _limits(self, sigma_max: float, y0: np.ndarray | None, dy0: np.ndarray | None, max_accel: float,
                max_path_accel: float, max_speed: float) -> tuple[np.ndarray, np.ndarray]:
        """Path-speed cap (m/s, per grid point) and path-acceleration bound (m/s^2, per grid
        interval) of the rolled-out position path under the bend limit.

        The world velocity is ``g ds/dt`` along the path, ``g = |dy/dsigma| / L`` (1 on a path
        followed at its learned rate; above 1 while a start velocity that does not match the
        path decays). The cap keeps the bend term ``|d2y/dsigma2| (ds/dt / L)^2`` under
        ``max_accel`` and the world speed ``g ds/dt`` under ``1.05 max_speed``; the bound keeps the
        world tangential acceleration ``g d2s/dt2`` under ``max_path_accel``.
        """
        L = self.length
        path = self.position.rollout_phase(sigma_max, y0, dy0)
        a = np.linalg.norm(path.ddy, axis=1)
        a = np.maximum(a, np.concatenate([a[1:], a[-1:]]))  # ddy is linear in between
        g = np.linalg.norm(path.dy, axis=1) / L
        cap = np.minimum(L * np.sqrt(max_accel / np.maximum(a, 1e-12)), 1.05 * max_speed / np.maximum(g, 1.0))
        gi = np.maximum(np.maximum(g[:-1], g[1:]), 1.0) if len(g) > 1 else np.maximum(g, 1.0)
        return cap, max_path_accel / gi

    def start_rate(self, ds0: float, y0: np.ndarray, v0: np.ndarray, sigma_max: float, max_accel: float,
                   max_path_accel: float, iterations: int = 12) -> float:
        """The path speed (m/s, at most ``ds0``) to start at so that the bend right after the start
        can be taken within the bend limit.

        A start at ``ds0`` whose path turns right away (``v0`` pointing away from the learned
        path, e.g. a stroke reversal) would need to slow down faster than ``max_path_accel`` to
        keep under ``max_accel``. Starting at a lower path speed ``r`` keeps the world velocity
        ``v0`` (``dy0 = L v0 / r``) and widens the turn: the path carries on along ``v0`` for
        longer. Only the start transient counts, the first ``5 / alpha_z`` of the phase (where the
        mismatch of ``dy0`` has not yet decayed); bends further on are slowed for by the profile.
        The widening is bounded: the path may carry on along ``v0`` at most ``|v0|^2 / max_accel``
        (twice the braking distance) further than it does from ``ds0``. Within that, the largest
        ``r`` whose cap, after the deceleration pass of :meth:`PathSpeedProfile.limited`, admits
        ``r`` at the start is found by bisection; if none does, the widest turn allowed is taken.
        """
        h = self.length / self.config.n_steps
        window = max(2, int(np.ceil(5.0 / self.config.alpha_z * self.config.n_steps)) + 1)
        sig_w = min(sigma_max, window / self.config.n_steps)
        speed = float(np.linalg.norm(v0))
        if speed < 1e-9:  # at rest: nothing to carry on along
            return ds0
        u = v0 / speed

        def reachable(r: float) -> bool:
            v, acc = self._limits(sig_w, y0, self.length * v0 / r, max_accel, max_path_accel, np.inf)
            return float(braking_limit(v[:window], h, acc[: window - 1])[0]) >= r

        def excursion(r: float) -> float:  # m the path goes along v0 beyond the start
            y = self.position.rollout_phase(min(sigma_max, 4 * window / self.config.n_steps), y0,
                                            self.length * v0 / r).y
            return float(np.max((y - y0) @ u))

        if reachable(ds0):
            return ds0
        budget = excursion(ds0) + speed**2 / max_accel
        lo, hi = min(1e-3, 0.5 * ds0), ds0  # the smallest r within the excursion budget
        if excursion(lo) > budget:
            for _ in range(iterations):
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if excursion(mid) <= budget else (mid, hi)
            lo = hi
        if not reachable(lo):
            return lo
        hi = ds0
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if reachable(mid) else (lo, mid)
        return lo


def splice(old: PoseTrajectory, new: PoseTrajectory, t_switch: float, blend: float = 0.0) -> PoseTrajectory:
    """Hand over from ``old`` to ``new`` at ``t_switch`` (old's time axis; ``new.t`` starts at 0).

    Returns old up to ``t_switch`` followed by new shifted by ``t_switch``. With ``blend`` > 0 the
    first ``blend`` seconds of new are cross-faded with the continuation of old (which must
    cover them) by a quintic smoothstep ``w`` (slerp for orientation; velocities and
    accelerations are blended with the derivative terms of ``w``).
    """
    k0 = old.index_at(t_switch)
    head = old.slice(old.t[0], old.t[k0] - 1e-9)
    t_new = new.t + old.t[k0]
    pos, quat = new.position.copy(), new.quat.copy()
    vel, omg = new.velocity.copy(), new.angular_velocity.copy()
    acc, alp = new.acceleration.copy(), new.angular_acceleration.copy()
    if blend > 0:
        m = new.t <= blend + 1e-12
        idx = k0 + np.arange(int(m.sum()))
        if idx[-1] >= len(old.t):
            raise DMPError("splice: the old trajectory does not cover the blend window")
        x = new.t[m] / blend
        w = (x**3 * (10 - 15 * x + 6 * x**2))[:, None]
        dw = (30 * x**2 * (1 - x) ** 2 / blend)[:, None]
        ddw = (60 * x * (1 - 3 * x + 2 * x**2) / blend**2)[:, None]
        dp = new.position[m] - old.position[idx]
        dv = new.velocity[m] - old.velocity[idx]
        pos[m] = old.position[idx] + w * dp
        vel[m] = old.velocity[idx] + w * dv + dw * dp
        acc[m] = old.acceleration[idx] + w * (new.acceleration[m] - old.acceleration[idx]) + 2 * dw * dv + ddw * dp
        quat[m] = Q.slerp(old.quat[idx], new.quat[m], w[:, 0])
        omg[m] = old.angular_velocity[idx] + w * (new.angular_velocity[m] - old.angular_velocity[idx])
        alp[m] = old.angular_acceleration[idx] + w * (new.angular_acceleration[m] - old.angular_acceleration[idx])
    return PoseTrajectory(
        np.concatenate([head.t, t_new]), np.concatenate([head.position, pos]),
        Q.make_continuous(np.concatenate([head.quat, quat])), np.concatenate([head.velocity, vel]),
        np.concatenate([head.angular_velocity, omg]), np.concatenate([head.acceleration, acc]),
        np.concatenate([head.angular_acceleration, alp]), old.saturated or new.saturated)


def next_segment(current: PoseTrajectory | None, t_switch: float, positions: np.ndarray, quats: np.ndarray,
                 duration: float, *, intent_dt: float = 0.1, speed: float | None = None, rate: float = 1000.0,
                 blend: float = 0.0, start: PoseState | None = None, config: DMPConfig | None = None,
                 blend_time: float = 0.1) -> PoseTrajectory:
    """Fit the next segment and hand over to it at ``t_switch`` (the rule in the module docstring).

    Args:
        current: the reference being executed (None for the first segment: ``start`` is used,
            or the first intent at rest).
        t_switch: hand-over time on ``current``'s time axis (s).
        positions, quats: the mapped intents (N, 3) / (N, 4) of the new segment.
        duration: how long the new plan runs (s) (it must cover the next hand-over plus ``blend``).
        intent_dt: time between intents (s); the cruise path speed defaults to the intents'
            arc length / ((N - 1) intent_dt).
        speed: explicit cruise path speed (m/s) instead.
        blend: cross-fade window (s) of :func:`splice`.
        start: overrides the start state (e.g. the measured robot state instead of the reference).
        blend_time: time (s) over which the path speed moves from the start state's to the cruise speed.

    Returns:
        The spliced reference (``current`` up to ``t_switch``, then the new segment), or the new
        segment alone when ``current`` is None.
    """
    dmp = PoseDMP(config).fit(positions, quats)
    if start is None:
        start = current.state_at(t_switch) if current is not None else PoseState(
            np.asarray(positions[0], float), Q.normalize(quats[0]), np.zeros(3), np.zeros(3))
    cruise = dmp.length / ((len(positions) - 1) * intent_dt) if speed is None else float(speed)
    profile = PathSpeedProfile.constant(cruise, duration, rate, start_speed=start.speed, blend_time=blend_time)
    new = dmp.plan(profile, start)
    if current is None:
        return new
    return splice(current, new, t_switch, blend)
