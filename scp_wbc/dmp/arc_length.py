"""Arc-length DMP (AL-DMP, Gaspar et al. 2018), Section III-B of the paper.

    L z' = alpha_z (beta_z (g - y) - z) + F(x),   L y' = z,   L x' = -alpha_x x,

with ``' = d/ds`` (s: arc length, L: total arc length), so ``x(s) = exp(-alpha_x s / L)`` and
``z = L dy/ds`` (``|z| = L`` on the demonstration). Learning: the demonstrated points are
interpolated by a natural cubic spline over chord length, re-parameterised by arc length on the
grid ``sigma_k = s_k / L``; the forcing target ``F = dz/dsigma - alpha_z (beta_z (g - y) - z)``
is fitted by ridge-regularised least squares. Rollout integrates the (linear) system exactly
with a first-order hold on F (:func:`scp_wbc.dmp.phase.linear_propagator`) from any start
state, then samples it with a path-speed profile: ``p(t) = y(s(t))``,
``v = y_s ds/dt``, ``a = y_ss (ds/dt)^2 + y_s d2s/dt2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scp_wbc.dmp.phase import DMPConfig, DMPError, NaturalCubic, basis, linear_propagator
from scp_wbc.dmp.profile import PathSpeedProfile


@dataclass
class PhasePath:
    """A rollout on the phase grid: ``sigma`` (K,), ``y`` (K, D), ``dy`` = dy/dsigma, ``ddy`` = d2y/dsigma2,
    ``length`` L (the unit of s), ``saturated`` when a request went past ``max_phase``."""

    sigma: np.ndarray
    y: np.ndarray
    dy: np.ndarray
    ddy: np.ndarray
    length: float
    saturated: bool = False


def check_points(points: np.ndarray, name: str = "points", dim: int = 3) -> np.ndarray:
    p = np.asarray(points, float)
    if p.ndim != 2 or p.shape[1] != dim:
        raise DMPError(f"{name}: expected shape (N, {dim}), got {p.shape}")
    if len(p) < 2:
        raise DMPError(f"{name}: a segment needs at least two points, got {len(p)}")
    if not np.all(np.isfinite(p)):
        raise DMPError(f"{name}: contains NaN or inf")
    return p


def arc_length_grid(points: np.ndarray, n_steps: int, min_length: float = 1e-9, extra: np.ndarray | None = None,
                    min_radius: float = 0.0):
    """Spline through ``points`` (N, 3) re-sampled at uniform arc length.

    The natural cubic spline is over chord length; the arc length is measured on a dense
    sampling of it and inverted by linear interpolation. Returns (L, y, dy/dsigma, d2y/dsigma2)
    on ``sigma_k = k / n_steps``, k = 0..n_steps, plus ``extra`` channels (N, E) interpolated by
    the same spline and evaluated at the same grid points (or None). Duplicate consecutive
    points are merged (the last sample's ``extra`` is kept); a path shorter than ``min_length``
    raises :class:`DMPError`. With ``min_radius`` > 0 (m) the learned curvature is capped at
    ``1 / min_radius``: a reversal (a cusp, where the curvature is unbounded) is learned as a
    turn of that radius instead of an impulse of the forcing term.
    """
    p = check_points(points)
    chord = np.linalg.norm(np.diff(p, axis=0), axis=1)
    # keep the last of each run of coincident points
    keep = np.concatenate([chord > 1e-12, [True]])
    p = p[keep]
    if len(p) < 2:
        raise DMPError("points: all points coincide; a segment needs two distinct points")
    c = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    vals = p if extra is None else np.concatenate([p, np.asarray(extra, float)[keep]], axis=1)
    spline = NaturalCubic(c, vals)
    dense = np.linspace(0.0, c[-1], 2 * n_steps + 1)
    yd = spline(dense, 0)[0][:, :3]
    seg = np.sqrt(np.einsum("ij,ij->i", np.diff(yd, axis=0), np.diff(yd, axis=0)))
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    L = float(arc[-1])
    if L < min_length:
        raise DMPError(f"points: path length {L:.3g} m is too short for an arc-length DMP (min {min_length:.3g} m)")
    c_grid = np.interp(np.linspace(0.0, L, n_steps + 1), arc, dense)
    v, vc, vcc = spline(c_grid, 2)
    yc, ycc = vc[:, :3], vcc[:, :3]
    speed = np.sqrt(np.einsum("ij,ij->i", yc, yc))[:, None]
    # a reversal is a cusp: |dy/dc| -> 0 there and the curvature is unbounded
    speed = np.maximum(speed, 1e-3 * max(float(np.median(speed)), 1e-12))
    t = yc / speed
    dy = L * t
    kappa = (ycc - np.einsum("ij,ij->i", ycc, t)[:, None] * t) / speed**2  # curvature vector, 1/m
    if min_radius > 0:
        k_norm = np.linalg.norm(kappa, axis=1, keepdims=True)
        kappa = kappa * np.minimum(1.0, (1.0 / min_radius) / np.maximum(k_norm, 1e-12))
    ddy = L**2 * kappa
    return L, v[:, :3], dy, ddy, (None if extra is None else v[:, 3:])


class ArcLengthDMP:
    """AL-DMP for a 3-D (or D-dimensional) path; see the module docstring for the equations."""

    def __init__(self, config: DMPConfig | None = None):
        self.config = config or DMPConfig()
        self.config.validate("DMPConfig")
        self.weights: np.ndarray | None = None  # (n_basis, D)
        self.goal: np.ndarray | None = None
        self.length: float = 0.0
        self.start: np.ndarray | None = None
        self.start_dy: np.ndarray | None = None

    def fit_grid(self, length: float, y: np.ndarray, dy: np.ndarray, ddy: np.ndarray) -> "ArcLengthDMP":
        """Learn from a path already sampled on the grid (y, dy/dsigma, d2y/dsigma2 at sigma_k)."""
        cfg = self.config
        az, bz = cfg.alpha_z, cfg.beta
        _, _, solver = basis(cfg)
        g = y[-1]
        target = ddy - az * (bz * (g - y) - dy)
        self.weights = solver @ target
        self.goal, self.length = g.copy(), float(length)
        self.start, self.start_dy = y[0].copy(), dy[0].copy()
        return self

    def fit(self, points: np.ndarray) -> "ArcLengthDMP":
        """Learn from demonstrated points (N >= 2, 3) in path order (world m)."""
        L, y, dy, ddy, _ = arc_length_grid(points, self.config.n_steps, min_radius=self.config.min_radius)
        return self.fit_grid(L, y, dy, ddy)

    def _check_fitted(self) -> None:
        if self.weights is None:
            raise DMPError("ArcLengthDMP: fit() must be called before a rollout")

    def forcing(self, k_max: int) -> np.ndarray:
        """F at grid points 0..k_max (k_max+1, D)."""
        _, X, _ = basis(self.config)
        return X[: k_max + 1] @ self.weights

    def rollout_phase(self, sigma_max: float = 1.0, y0: np.ndarray | None = None,
                      dy0: np.ndarray | None = None) -> PhasePath:
        """Integrate on the grid up to ``sigma_max`` from ``y0`` and ``dy0`` = dy/dsigma (= L dy/ds)
        (defaults: the demonstration's start). Exact for the linear system with F linear between
        grid points."""
        self._check_fitted()
        cfg = self.config
        saturated = sigma_max > cfg.max_phase + 1e-12
        k = int(np.ceil(min(sigma_max, cfg.max_phase) * cfg.n_steps - 1e-9))
        k = max(k, 1)
        az, bz = cfg.alpha_z, cfg.beta
        y0 = self.start if y0 is None else np.asarray(y0, float)
        dy0 = self.start_dy if dy0 is None else np.asarray(dy0, float)
        P, T = linear_propagator(cfg)
        F = self.forcing(k)
        u = az * bz * self.goal + F  # (k+1, D)
        xi0 = np.stack([y0, dy0])  # (2, D)
        xi = P[: k + 1] @ xi0 + T[: k + 1, :, : k + 1] @ u
        y, dy = xi[:, 0], xi[:, 1]
        ddy = az * (bz * (self.goal - y) - dy) + F
        sigma = np.arange(k + 1) / cfg.n_steps
        return PhasePath(sigma, y, dy, ddy, self.length, saturated)

    def rollout(self, profile: PathSpeedProfile, y0: np.ndarray | None = None, v0: np.ndarray | None = None):
        """Sample the path in time: returns (position, velocity, acceleration) (T, D) for the profile.

        ``profile.s`` is arc length (m) from the segment start. ``v0`` (world m/s) sets the start
        state ``dy0 = L v0 / ds(0)`` (ignored when ``ds(0) == 0``).
        """
        self._check_fitted()
        dy0 = None
        if v0 is not None and profile.ds[0] > 1e-9:
            dy0 = self.length * np.asarray(v0, float) / profile.ds[0]
        path = self.rollout_phase(float(profile.s[-1]) / self.length, y0, dy0)
        return sample_in_time(path, profile)


def _locate(path: PhasePath, sigma: np.ndarray):
    n = len(path.sigma) - 1
    h = path.sigma[1] - path.sigma[0]
    sig = np.clip(sigma, 0.0, path.sigma[-1])
    k = np.minimum((sig / h).astype(int), n - 1)
    tau = (sig - k * h) / h
    return k, tau, h


def sample_in_time(path: PhasePath, profile: PathSpeedProfile):
    """Position, velocity, acceleration (T, D) of a phase path under a timing law.

    Position uses cubic Hermite interpolation with the grid slopes ``dy``; ``dy`` and ``ddy`` are
    interpolated linearly. Beyond the grid the last state is held.
    """
    L = path.length
    sigma = profile.s / L
    ds = (profile.ds / L)[:, None]
    dds = (profile.dds / L)[:, None]
    k, tau, h = _locate(path, sigma)
    y, dy, ddy = path.y, path.dy, path.ddy
    D = y.shape[1]
    # per-interval polynomial coefficients, gathered once: Hermite position (slopes dy), linear dy, ddy
    m0, m1 = dy[:-1] * h, dy[1:] * h
    dyy = y[1:] - y[:-1]
    C = np.concatenate([y[:-1], m0, 3 * dyy - 2 * m0 - m1, -2 * dyy + m0 + m1,
                        dy[:-1], dy[1:] - dy[:-1], ddy[:-1], ddy[1:] - ddy[:-1]], axis=1)[k]
    t = tau[:, None]
    c = [C[:, i * D:(i + 1) * D] for i in range(8)]
    pos = c[0] + t * (c[1] + t * (c[2] + t * c[3]))
    vdy = c[4] + t * c[5]
    addy = c[6] + t * c[7]
    return pos, vdy * ds, addy * (ds * ds) + vdy * dds
