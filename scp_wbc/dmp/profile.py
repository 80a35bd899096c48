"""Path-speed profiles: the timing law s(t) that samples a geometric-phase DMP in time."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scp_wbc.dmp.phase import DMPError


def _interval_accel(max_accel: float | np.ndarray, n_points: int, h: float) -> np.ndarray:
    """``max_accel`` (scalar or one per grid interval) as one value per interval of ``n_points``."""
    n_int = max(n_points - 1, 1)
    acc = np.asarray(max_accel, float)
    acc = np.full(n_int, float(acc)) if acc.ndim == 0 else acc
    if h <= 0 or acc.shape != (n_int,) or not np.all(acc > 0):
        raise DMPError(f"speed limit: need grid step > 0 and max_accel > 0, a scalar or one per grid "
                       f"interval ({n_int}); got h = {h}, max_accel of shape {acc.shape}, min {acc.min():g}")
    return acc


def braking_limit(v_cap: np.ndarray, h: float, max_accel: float | np.ndarray) -> np.ndarray:
    """The speed cap (m/s per grid point, step ``h`` m) lowered so that every later value can be
    met by slowing down at most ``max_accel`` m/s^2 (a scalar or one per grid interval): the
    backward pass of :meth:`PathSpeedProfile.limited`."""
    v = np.maximum(np.asarray(v_cap, float), 0.0).copy()
    two_ah = (2.0 * h * _interval_accel(max_accel, len(v), h)).tolist()
    for j in range(len(v) - 2, -1, -1):
        v[j] = min(v[j], math.sqrt(v[j + 1] ** 2 + two_ah[j]))
    return v


@dataclass
class PathSpeedProfile:
    """Timing law on a path: times ``t`` (T,) s, path length ``s`` (T,) (m for positions),
    speed ``ds`` (T,) and acceleration ``dds`` (T,) along the path. ``s`` must not decrease."""

    t: np.ndarray
    s: np.ndarray
    ds: np.ndarray
    dds: np.ndarray

    def __post_init__(self) -> None:
        arrs = [np.asarray(a, float) for a in (self.t, self.s, self.ds, self.dds)]
        n = len(arrs[0])
        if n == 0 or any(a.shape != (n,) for a in arrs):
            raise DMPError("speed profile: t, s, ds, dds must be 1-D arrays of one non-zero length")
        if not all(np.all(np.isfinite(a)) for a in arrs):
            raise DMPError("speed profile contains NaN or inf")
        if np.any(arrs[2] < 0) or np.any(np.diff(arrs[1]) < -1e-12):
            raise DMPError("speed profile: the path speed must be non-negative (s non-decreasing)")
        self.t, self.s, self.ds, self.dds = arrs

    @classmethod
    def constant(cls, speed: float, duration: float, rate: float = 1000.0, start_speed: float | None = None,
                 blend_time: float = 0.1, s0: float = 0.0) -> "PathSpeedProfile":
        """Cruise at ``speed`` (>= 0) for ``duration`` s sampled at ``rate`` Hz (both ends included).

        With ``start_speed`` the speed moves from it to ``speed`` over ``blend_time`` s by a
        quintic smoothstep (continuous speed and acceleration), so a segment can start at the
        robot's current path speed.
        """
        if speed < 0 or duration <= 0 or rate <= 0:
            raise DMPError(f"speed profile: need speed >= 0, duration > 0, rate > 0 (got {speed}, {duration}, {rate})")
        n = int(round(duration * rate)) + 1
        t = np.arange(n) / rate
        v0 = speed if start_speed is None else float(start_speed)
        if v0 < 0:
            raise DMPError(f"speed profile: start_speed must be >= 0, got {v0}")
        tau = max(float(blend_time), 1e-9)
        x = np.clip(t / tau, 0.0, 1.0)
        phi = x**3 * (10 - 15 * x + 6 * x**2)
        dphi = np.where(t < tau, 30 * x**2 * (1 - x) ** 2 / tau, 0.0)
        iphi = tau * (x**6 - 3 * x**5 + 2.5 * x**4) + np.maximum(t - tau, 0.0)
        ds = v0 + (speed - v0) * phi
        s = s0 + v0 * t + (speed - v0) * iphi
        dds = (speed - v0) * dphi
        return cls(t, s, ds, dds)

    def limited(self, v_cap: np.ndarray, h: float, max_accel: float | np.ndarray) -> "PathSpeedProfile":
        """The same timing law with the path speed kept under a speed limit that varies along the path.

        ``v_cap[j]`` (>= 0) is the largest allowed speed at ``s = j h`` (its square linear between
        grid points, i.e. constant deceleration; the last value beyond). The limit is first made
        reachable with path accelerations of at most ``max_accel`` (a scalar, or one value per
        grid interval ``[j h, (j + 1) h]``; a backward and a forward pass over the grid), then the
        speed is ``min(ds(t), limit(s(t)))``, integrated from ``s[0]``; unlimited samples keep
        their ``dds``. The profile keeps its times, so a limited one ends earlier on the path.
        """
        v = braking_limit(v_cap, h, max_accel)
        two_ah = (2.0 * h * _interval_accel(max_accel, len(v), h)).tolist()
        for j in range(1, len(v)):
            v[j] = min(v[j], math.sqrt(v[j - 1] ** 2 + two_ah[j - 1]))
        n = len(self.t)
        ds_in, t = self.ds, self.t
        s = np.empty(n)
        ds = np.empty(n)
        cur = float(self.s[0])
        last = len(v) - 1
        vl = (v * v).tolist()
        for i in range(n):
            x = max(cur, 0.0) / h
            j = int(x)
            lim = math.sqrt(vl[last] if j >= last else vl[j] + (x - j) * (vl[j + 1] - vl[j]))
            d = min(float(ds_in[i]), lim)
            s[i], ds[i] = cur, d
            if i + 1 < n:
                cur += d * float(t[i + 1] - t[i])
        capped = ds < ds_in - 1e-12
        if not capped.any():
            return PathSpeedProfile(t.copy(), self.s.copy(), self.ds.copy(), self.dds.copy())
        dds = np.where(capped, np.gradient(ds, t) if n > 1 else 0.0, self.dds)
        return PathSpeedProfile(t.copy(), s, ds, dds)

    def scaled(self, factor: float) -> "PathSpeedProfile":
        """The same path sampled ``factor`` times faster (time axis divided by ``factor``)."""
        if factor <= 0:
            raise DMPError(f"speed profile: scale factor must be > 0, got {factor}")
        return PathSpeedProfile(self.t / factor, self.s.copy(), self.ds * factor, self.dds * factor**2)
