"""Shared machinery of the geometric-phase DMPs (Section III-B).

Both DMPs are integrated in the normalised path variable ``sigma = s / L`` (arc length over total
arc length for AL-DMP, geodesic length over total geodesic length for Geo-DMP), on a fixed grid
``sigma_k = k h``, ``h = 1 / n_steps``. With ``' = d/ds`` the paper's ``L z' = ...`` reads
``dz/dsigma = ...``; the phase is ``x(sigma) = exp(-alpha_x sigma)`` (eq. phase) and the forcing
term is ``F(x) = x * sum_i psi_i(x) w_i / sum_i psi_i(x)`` with Gaussian basis functions
``psi_i = exp(-h_i (x - c_i)^2)`` whose centres are equally spaced in ``sigma`` over [0, 1].
Since the grid never depends on time or speed, the spatial path is speed independent; time
enters only when a rollout samples the path with a speed profile.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg import expm

from scp_wbc.config import ConfigError, check_range


class DMPError(ValueError):
    """Invalid demonstration or rollout input for a DMP."""


@dataclass(frozen=True)
class DMPConfig:
    """Gains and discretisation of AL-DMP / Geo-DMP.

    alpha_z, beta_z: transformation-system damping and stiffness (beta_z None -> alpha_z / 4,
    critical damping). alpha_x: phase decay (x(1) = exp(-alpha_x)). n_basis: RBFs of F(x).
    ridge: relative ridge of the least-squares fit. n_steps: grid steps per unit of sigma.
    max_phase: largest sigma a rollout may reach (beyond sigma = 1 the system converges to g);
    requests beyond it are held at max_phase and reported (``saturated``). min_radius: smallest
    turning radius (m) learned from a path; sharper turns, and reversals (cusps), are learned
    rounded to it (0: learn the curvature as it is).
    """

    alpha_z: float = 25.0
    beta_z: float | None = None
    alpha_x: float = 4.0
    n_basis: int = 15
    ridge: float = 1e-8
    n_steps: int = 64
    max_phase: float = 2.0
    min_radius: float = 0.01

    @property
    def beta(self) -> float:
        return self.alpha_z / 4.0 if self.beta_z is None else self.beta_z

    def validate(self, source: str) -> None:
        check_range(source, "alpha_z", self.alpha_z, 1e-3, 1e4)
        if self.beta_z is not None:
            check_range(source, "beta_z", self.beta_z, 1e-3, 1e4)
        check_range(source, "alpha_x", self.alpha_x, 1e-3, 100.0)
        if not 2 <= self.n_basis <= 500:
            raise ConfigError(f"{source}: key 'n_basis': expected an integer in [2, 500], got {self.n_basis}")
        check_range(source, "ridge", self.ridge, 0.0, 1.0)
        check_range(source, "min_radius", self.min_radius, 0.0, 1.0)
        if not 8 <= self.n_steps <= 100_000:
            raise ConfigError(f"{source}: key 'n_steps': expected an integer in [8, 100000], got {self.n_steps}")
        check_range(source, "max_phase", self.max_phase, 1.0, 100.0)

    @property
    def n_max(self) -> int:
        """Grid steps up to ``max_phase``."""
        return int(np.ceil(self.max_phase * self.n_steps))


@lru_cache(maxsize=32)
def basis(cfg: DMPConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid phase ``x_k`` (n_max+1,), forcing design ``X`` (n_max+1, n_basis) with rows
    ``x psi(x) / sum psi(x)``, and the ridge solver ``(X0^T X0 + lam I)^-1 X0^T`` for the
    demonstrated part ``sigma in [0, 1]`` (rows 0..n_steps)."""
    n = cfg.n_steps
    sigma = np.arange(cfg.n_max + 1) / n
    x = np.exp(-cfg.alpha_x * sigma)
    c = np.exp(-cfg.alpha_x * np.linspace(0.0, 1.0, cfg.n_basis))
    dc = np.abs(np.diff(c))
    width = 1.0 / (0.65 * np.append(dc, dc[-1])) ** 2
    psi = np.exp(-width * (x[:, None] - c) ** 2)
    X = x[:, None] * psi / np.maximum(psi.sum(axis=1, keepdims=True), 1e-300)
    X0 = X[: n + 1]
    G = X0.T @ X0
    lam = cfg.ridge * max(float(np.mean(np.diag(G))), 1e-300)
    solver = np.linalg.solve(G + lam * np.eye(cfg.n_basis), X0.T)
    return x, X, solver


@lru_cache(maxsize=32)
def linear_propagator(cfg: DMPConfig) -> tuple[np.ndarray, np.ndarray]:
    """Exact first-order-hold discretisation of ``d[y; z]/dsigma = A [y; z] + b u`` with
    ``A = [[0, 1], [-alpha_z beta_z, -alpha_z]]``, ``b = [0, 1]`` on the grid.

    Returns ``P`` (n_max+1, 2, 2) with ``P[k] = Phi^k`` and ``T`` (n_max+1, 2, n_max+1) with
    ``xi_k = P[k] xi_0 + T[k] u`` (u (n_max+1, D) linear between grid points), so a whole
    rollout is two batched matrix products.
    """
    h = 1.0 / cfg.n_steps
    az, bz = cfg.alpha_z, cfg.beta
    M = np.zeros((4, 4))
    M[:2, :2] = np.array([[0.0, 1.0], [-az * bz, -az]]) * h
    M[:2, 2] = np.array([0.0, 1.0]) * h
    M[2, 3] = 1.0
    E = expm(M)
    Phi, Ga, Gb = E[:2, :2], E[:2, 2], E[:2, 3]
    g0, g1 = Ga - Gb, Gb
    n = cfg.n_max
    P = np.empty((n + 1, 2, 2))
    P[0] = np.eye(2)
    for k in range(1, n + 1):
        P[k] = Phi @ P[k - 1]
    # T[k, j] = Phi^(k-1-j) g0 (j < k) + Phi^(k-j) g1 (1 <= j <= k)
    T = np.zeros((n + 1, n + 1, 2))
    Pg0 = P @ g0  # (n+1, 2): Phi^m g0
    Pg1 = P @ g1
    k_idx, j_idx = np.tril_indices(n + 1, -1)
    T[k_idx, j_idx] += Pg0[k_idx - 1 - j_idx]
    k_idx, j_idx = np.tril_indices(n + 1, 0)
    mask = j_idx >= 1
    T[k_idx[mask], j_idx[mask]] += Pg1[k_idx[mask] - j_idx[mask]]
    return P, np.ascontiguousarray(T.transpose(0, 2, 1))


def _natural_second_derivatives(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Second derivatives (N, D) of the natural cubic spline through (x, y) (M_0 = M_{N-1} = 0)."""
    n = len(x)
    M = np.zeros_like(y)
    if n < 3:
        return M
    hx = np.diff(x)
    slope = np.diff(y, axis=0) / hx[:, None]
    rhs = 6.0 * (slope[1:] - slope[:-1])  # (n-2, D)
    A = np.zeros((n - 2, n - 2))
    i = np.arange(n - 2)
    A[i, i] = 2.0 * (hx[:-1] + hx[1:])
    A[i[1:], i[:-1]] = hx[1:-1]
    A[i[:-1], i[1:]] = hx[1:-1]
    M[1:-1] = np.linalg.solve(A, rhs)
    return M


class NaturalCubic:
    """Natural cubic spline through ``values`` (N, D) at increasing ``params`` (N,) (linear for N == 2)."""

    def __init__(self, params: np.ndarray, values: np.ndarray):
        self.x = np.asarray(params, float)
        self.y = np.asarray(values, float)
        self.M = _natural_second_derivatives(self.x, self.y)

    def __call__(self, query: np.ndarray, nu: int = 0) -> list[np.ndarray]:
        """Value and its first ``nu`` (<= 2) derivatives at ``query`` (Q,): list of (Q, D)."""
        x, y, M = self.x, self.y, self.M
        k = np.clip(np.searchsorted(x, query, side="right") - 1, 0, len(x) - 2)
        h = (x[k + 1] - x[k])[:, None]
        a = (x[k + 1][:, None] - query[:, None]) / h
        b = 1.0 - a
        y0, y1, M0, M1 = y[k], y[k + 1], M[k], M[k + 1]
        out = [a * y0 + b * y1 + ((a**3 - a) * M0 + (b**3 - b) * M1) * (h * h / 6.0)]
        if nu >= 1:
            out.append((y1 - y0) / h + ((1.0 - 3.0 * a**2) * M0 + (3.0 * b**2 - 1.0) * M1) * (h / 6.0))
        if nu >= 2:
            out.append(a * M0 + b * M1)
        return out


def smooth_resample(params: np.ndarray, values: np.ndarray, query: np.ndarray, nu: int = 2) -> list[np.ndarray]:
    """Natural cubic spline through ``values`` (N, D) at ``params`` (N,): value and first ``nu``
    derivatives at ``query``."""
    return NaturalCubic(params, values)(np.asarray(query, float), nu)
