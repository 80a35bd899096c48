"""Geodesic quaternion DMP (Geo-DMP), Section III-B of the paper.

    L eta' = alpha_z (beta_z 2 log^q(q_g * conj(q)) - eta) + f_q(x),
    L q'   = 1/2 eta * q,          L x' = -alpha_x x,

with ``' = d/dg``, g the geodesic length (eq. geodesic length: the sum of
``2 ||log^q(q_k * conj(q_{k+1}))||`` along the demonstration), L its total and
``x = exp(-alpha_x g / L)`` (eq. phase). ``eta`` is the world-frame rotation rate per unit of
normalised phase ``sigma = g / L`` (``omega = eta dsigma/dt``).

Discretisation on the phase grid (step h): semi-implicit Euler with exponential-map updates,
``eta_{k+1} = eta_k + h (alpha_z (beta_z e_k - eta_k) + f_k)``,
``q_{k+1} = exp(h eta_{k+1} / 2) * q_k``, ``e_k = 2 log^q(q_g conj(q_k))`` (shorter arc).
The forcing targets are computed with the same scheme from the (spline-smoothed) demonstration
on the grid, so the learned system reproduces it up to the least-squares fit of f.
The phase variable of the demonstration can be replaced (``fit(..., phase=...)``): the
synchronised pose DMP passes the arc-length fraction so that both systems share one phase.
"""

from __future__ import annotations

import math

import numpy as np

from scp_wbc import quaternion as Q
from scp_wbc.dmp.arc_length import PhasePath
from scp_wbc.dmp.phase import DMPConfig, DMPError, basis, smooth_resample
from scp_wbc.dmp.profile import PathSpeedProfile


def geodesic_length(quats: np.ndarray) -> np.ndarray:
    """Cumulative geodesic length g_n (N,) in rad of a quaternion sequence, eq. (geodesic length)."""
    q = Q.normalize(quats)
    steps = Q.distance(q[:-1], q[1:])
    return np.concatenate([[0.0], np.cumsum(steps)])


def quat_grid(quats: np.ndarray, phase: np.ndarray, n_steps: int) -> np.ndarray:
    """Smooth sign-continuous quaternions (n_steps+1, 4) at ``sigma_k = k / n_steps``.

    A natural cubic spline is fitted to the rotation vectors ``2 log(q_k conj(q_0))`` over the
    demonstration's ``phase`` (N,) in [0, 1] (relative rotations must stay below pi).
    """
    q = Q.make_continuous(Q.normalize(quats))
    rel = Q.quat_to_rotvec(Q.mul(q, Q.conj(q[0])))
    grid = np.linspace(0.0, 1.0, n_steps + 1)
    (r,) = smooth_resample(phase, rel, grid, nu=0)
    return Q.make_continuous(Q.mul(Q.quat_from_rotvec(r), q[0]))


def _integrate(q0, eta0, qg, f, h, az, bz, n):
    """Scalar-python loop of the discrete Geo-DMP (fast for the small n used here).

    Returns quaternions (n+1, 4), eta (n+1, 3) and d eta / d sigma (n+1, 3) at the grid points.
    """
    qw, qx, qy, qz = (float(v) for v in q0)
    ex, ey, ez = (float(v) for v in eta0)
    gw, gx, gy, gz = (float(v) for v in qg)
    out_q = [(qw, qx, qy, qz)]
    out_e = [(ex, ey, ez)]
    out_d = []
    hh = 0.5 * h
    azbz = az * bz
    sqrt, atan2, cos, sin = math.sqrt, math.atan2, math.cos, math.sin
    for k, (f0, f1, f2) in enumerate(f.tolist()):
        # error quaternion d = q_g * conj(q), shorter arc, e = 2 log(d)
        dw = gw * qw + gx * qx + gy * qy + gz * qz
        dx = -gw * qx + gx * qw - gy * qz + gz * qy
        dy = -gw * qy + gx * qz + gy * qw - gz * qx
        dz = -gw * qz - gx * qy + gy * qx + gz * qw
        if dw < 0.0:
            dw, dx, dy, dz = -dw, -dx, -dy, -dz
        nv = sqrt(dx * dx + dy * dy + dz * dz)
        s = azbz * (2.0 * atan2(nv, dw) / nv if nv > 1e-12 else 2.0)
        ax = s * dx - az * ex + f0
        ay = s * dy - az * ey + f1
        a_z = s * dz - az * ez + f2
        out_d.append((ax, ay, a_z))
        if k == n:
            break
        ex += h * ax
        ey += h * ay
        ez += h * a_z
        rx, ry, rz = hh * ex, hh * ey, hh * ez
        nr = sqrt(rx * rx + ry * ry + rz * rz)
        cw = cos(nr)
        sc = sin(nr) / nr if nr > 1e-12 else 1.0
        rx, ry, rz = rx * sc, ry * sc, rz * sc
        qw, qx, qy, qz = (cw * qw - rx * qx - ry * qy - rz * qz,
                          cw * qx + rx * qw + ry * qz - rz * qy,
                          cw * qy - rx * qz + ry * qw + rz * qx,
                          cw * qz + rx * qy - ry * qx + rz * qw)
        out_q.append((qw, qx, qy, qz))
        out_e.append((ex, ey, ez))
    return np.array(out_q), np.array(out_e), np.array(out_d)


class GeodesicQuaternionDMP:
    """Geo-DMP for an orientation sequence; see the module docstring for the equations."""

    def __init__(self, config: DMPConfig | None = None):
        self.config = config or DMPConfig()
        self.config.validate("DMPConfig")
        self.weights: np.ndarray | None = None  # (n_basis, 3)
        self.goal: np.ndarray | None = None
        self.length: float = 0.0
        self.start: np.ndarray | None = None
        self.start_eta: np.ndarray | None = None

    def fit_grid(self, q: np.ndarray, length: float) -> "GeodesicQuaternionDMP":
        """Learn from sign-continuous quaternions ``q`` (n_steps+1, 4) on the phase grid."""
        cfg = self.config
        h = 1.0 / cfg.n_steps
        az, bz = cfg.alpha_z, cfg.beta
        qg = q[-1]
        eta = np.empty((len(q), 3))
        eta[1:] = Q.quat_to_rotvec(Q.mul(q[1:], Q.conj(q[:-1]))) / h
        eta[0] = eta[1]
        e = Q.quat_to_rotvec(Q.mul(qg, Q.conj(q[:-1])))
        target = np.zeros((len(q), 3))
        target[:-1] = (eta[1:] - eta[:-1]) / h - az * (bz * e - eta[:-1])
        # the last row has no successor; continue the final value (it multiplies x ~ exp(-alpha_x))
        target[-1] = target[-2]
        _, _, solver = basis(cfg)
        self.weights = solver @ target
        self.goal, self.length = qg.copy(), float(length)
        self.start, self.start_eta = q[0].copy(), eta[0].copy()
        return self

    def fit(self, quats: np.ndarray, phase: np.ndarray | None = None) -> "GeodesicQuaternionDMP":
        """Learn from an orientation sequence (N >= 2, 4) (w, x, y, z), normalised here.

        ``phase`` (N,) in [0, 1], increasing: the normalised phase of each sample (default: the
        geodesic-length fraction g_n / L of eq. geodesic length). ``length`` is then L (rad).
        """
        q = np.asarray(quats, float)
        if q.ndim != 2 or q.shape[1] != 4 or len(q) < 2:
            raise DMPError(f"quats: expected shape (N >= 2, 4), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise DMPError("quats: contains NaN or inf")
        try:
            q = Q.make_continuous(Q.normalize(q))
        except Q.QuaternionError as exc:
            raise DMPError(f"quats: {exc}") from exc
        g = geodesic_length(q)
        L = float(g[-1])
        if phase is None:
            if L < 1e-9:
                raise DMPError("quats: the orientation does not change; geodesic phase undefined "
                               "(pass an explicit phase)")
            phase = g / L
        phase = np.asarray(phase, float)
        if phase.shape != (len(q),) or np.any(np.diff(phase) <= 0) or phase[0] != 0 or abs(phase[-1] - 1) > 1e-9:
            raise DMPError("phase: expected strictly increasing values from 0 to 1, one per quaternion")
        return self.fit_grid(quat_grid(q, phase, self.config.n_steps), L)

    def rollout_phase(self, sigma_max: float = 1.0, q0: np.ndarray | None = None,
                      eta0: np.ndarray | None = None) -> "QuatPhasePath":
        """Integrate on the grid to ``sigma_max`` from ``q0`` and ``eta0`` (= omega / (dsigma/dt))."""
        if self.weights is None:
            raise DMPError("GeodesicQuaternionDMP: fit() must be called before a rollout")
        cfg = self.config
        saturated = sigma_max > cfg.max_phase + 1e-12
        k = max(1, int(np.ceil(min(sigma_max, cfg.max_phase) * cfg.n_steps - 1e-9)))
        q0 = self.start if q0 is None else Q.normalize(q0)
        eta0 = self.start_eta if eta0 is None else np.asarray(eta0, float)
        # the sign of q0 is kept along the rollout (the error term takes the shorter arc)
        _, X, _ = basis(cfg)
        f = X[: k + 1] @ self.weights
        q, eta, deta = _integrate(q0, eta0, self.goal, f, 1.0 / cfg.n_steps, cfg.alpha_z, cfg.beta, k)
        return QuatPhasePath(np.arange(k + 1) / cfg.n_steps, q, eta, deta, self.length, saturated)

    def rollout(self, profile: PathSpeedProfile, q0: np.ndarray | None = None, omega0: np.ndarray | None = None):
        """Sample in time with a geodesic-speed profile (``s`` in rad): (quats (T,4), omega (T,3),
        angular acceleration (T,3)), world frame."""
        if self.length <= 0:
            raise DMPError("GeodesicQuaternionDMP: zero geodesic length; drive it through PoseDMP instead")
        eta0 = None
        if omega0 is not None and profile.ds[0] > 1e-9:
            eta0 = self.length * np.asarray(omega0, float) / profile.ds[0]
        path = self.rollout_phase(float(profile.s[-1]) / self.length, q0, eta0)
        return sample_quat_in_time(path, profile.s / self.length, profile.ds / self.length,
                                   profile.dds / self.length)


class QuatPhasePath(PhasePath):
    """Orientation rollout on the grid: ``y`` quats (K, 4), ``dy`` eta (K, 3), ``ddy`` d eta/dsigma."""


def sample_quat_in_time(path: PhasePath, sigma: np.ndarray, dsigma: np.ndarray, ddsigma: np.ndarray):
    """Quaternions (geodesic between grid points), angular velocity ``eta dsigma/dt`` and
    acceleration ``deta/dsigma dsigma^2 + eta ddsigma`` (eta linear between grid points)."""
    n = len(path.sigma) - 1
    h = path.sigma[1] - path.sigma[0]
    sig = np.clip(sigma, 0.0, path.sigma[-1])
    k = np.minimum((sig / h).astype(int), n - 1)
    tau = ((sig - k * h) / h)[:, None]
    eta, deta = path.dy, path.ddy
    C = np.concatenate([path.y[:-1], eta[1:], eta[:-1], eta[1:] - eta[:-1], deta[:-1], deta[1:] - deta[:-1]],
                       axis=1)[k]
    # exact step rotation of the integrator: q_{k+1} = exp(h eta_{k+1} / 2) q_k
    q = Q.mul(Q.exp((0.5 * h) * tau * C[:, 4:7]), C[:, :4])
    e = C[:, 7:10] + tau * C[:, 10:13]
    de = C[:, 13:16] + tau * C[:, 16:19]
    ds = dsigma[:, None]
    return q, e * ds, de * (ds * ds) + e * ddsigma[:, None]
