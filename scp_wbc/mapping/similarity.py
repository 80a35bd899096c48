"""Similarity mapping of policy intents onto the encoded surface (Section III-A, eq. joint_loss).

Given predicted positions ``P_hat`` (N, 3), find surface coordinates (u_i, v_i) minimising

    L = sum_i ||P(u_i, v_i) - P_hat_i||^2 + lambda * sum_{i=2}^{N-1} KL(H_i^surf || H_i^raw),

where ``H_i`` is the local directional histogram of point i (the difference vectors of the
``window`` segments on each side of i) in the tangent plane of S at i (bin layout in
:mod:`scp_wbc.mapping.entropy`). The tangent frames are those of the closest points and are held
fixed during the optimisation. The optimised term uses soft (von Mises) binning; the exact
indicator histograms are reported. ``lambda`` has units m^2 per nat.

Optimisation: L-BFGS (scipy) over the 2N surface coordinates with analytic gradients, started
from the closest-point projection of every intent (Gauss-Newton, itself warm-started from the
previous segment's solution for intents near a previous intent). With ``lambda = 0`` the
result is the closest-point projection. Orientations: the surface model's orientation prior
(weighted Karcher mean, eq. weighted_orientation) at each mapped point (``orientation="prior"``,
the paper's choice), or slerp(prior, predicted, blend) (``"blend"``), or the predicted ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from scp_wbc import quaternion as Q
from scp_wbc.config import ConfigError, check_range
from scp_wbc.mapping.entropy import bin_centres, direction_angles, exact_histogram, kl_divergence, soft_assign
from scp_wbc.surface import SurfaceModel


class MappingError(ValueError):
    """Invalid intents for the similarity mapping (NaN, too few points, wrong shapes)."""


@dataclass
class MappingConfig:
    """Settings of the similarity mapping.

    lam: lambda of eq. joint_loss (m^2 per nat); 0 gives the closest-point projection.
    n_bins: J direction bins; kappa: von Mises concentration of the soft binning (rad^-2 scale);
    window: segments on each side of a point in its local histogram; eps: uniform mixing of
    histograms in the KL. max_iter, gtol, ftol: L-BFGS limits; the loss is optimised in mm^2
    over tangent-plane millimetres, so gtol is in mm (1e-2: positions within ~5 um of the optimum).
    orientation: "prior" | "blend" | "predicted"; blend: weight of the predicted orientation.
    previous_radius: m, an intent within this distance of a previous intent starts its
    projection from that intent's solution.
    """

    lam: float = 3e-5
    n_bins: int = 16
    kappa: float = 25.0
    window: int = 2
    eps: float = 1e-3
    max_iter: int = 60
    gtol: float = 1e-2
    ftol: float = 1e-10
    orientation: Literal["prior", "blend", "predicted"] = "prior"
    blend: float = 0.5
    previous_radius: float = 0.02

    def validate(self, source: str) -> None:
        check_range(source, "lam", self.lam, 0.0, 1.0)
        if not 2 <= self.n_bins <= 360:
            raise ConfigError(f"{source}: key 'n_bins': expected an integer in [2, 360], got {self.n_bins}")
        check_range(source, "kappa", self.kappa, 1e-3, 1e4)
        if not 1 <= self.window <= 100:
            raise ConfigError(f"{source}: key 'window': expected an integer in [1, 100], got {self.window}")
        check_range(source, "eps", self.eps, 1e-9, 0.5)
        check_range(source, "max_iter", self.max_iter, 1, 100_000)
        check_range(source, "gtol", self.gtol, 0.0, 1.0)
        check_range(source, "ftol", self.ftol, 0.0, 1.0)
        check_range(source, "blend", self.blend, 0.0, 1.0)
        check_range(source, "previous_radius", self.previous_radius, 0.0, 10.0)


@dataclass
class MappingResult:
    """Mapped segment.

    positions (N, 3) on S, quats (N, 4), uv (N, 2), normals (N, 3) (world); intents (N, 3) the
    raw input; residual (N,) ``||P_i - P_hat_i||`` m; surface_offset (N,) signed distance of each
    intent to S (m, + free side); kl_soft: optimised KL term (nats); kl_exact / kl_exact_initial:
    sum of exact local KLs at the solution / at the closest-point projection; kl_global: KL of
    the whole segment's exact histograms (one tangent frame at the middle point); loss: eq.
    joint_loss at the solution (m^2 units); iterations (L-BFGS), converged, in_domain (N,).
    """

    positions: np.ndarray
    quats: np.ndarray
    uv: np.ndarray
    normals: np.ndarray
    intents: np.ndarray
    residual: np.ndarray
    surface_offset: np.ndarray
    kl_soft: float
    kl_exact: float
    kl_exact_initial: float
    kl_global: float
    loss: float
    iterations: int
    converged: bool
    in_domain: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))


class _Problem:
    """Precomputed data and the analytic loss/gradient of eq. joint_loss for one segment."""

    def __init__(self, model: SurfaceModel, intents: np.ndarray, frames: np.ndarray, cfg: MappingConfig):
        self.model, self.cfg = model, cfg
        self.target = intents
        N = len(intents)
        w = cfg.window
        pi, pk = [], []
        for i in range(1, N - 1):
            for k in range(max(0, i - w), min(N - 1, i + w)):
                pi.append(i)
                pk.append(k)
        self.pair_i = np.array(pi, int)
        self.pair_k = np.array(pk, int)
        self.frames2 = frames[self.pair_i][:, :, :2]  # (Pp, 3, 2) tangent basis per pair
        raw_d = np.diff(intents, axis=0)
        a_raw = np.einsum("pc,pca->pa", raw_d[self.pair_k], self.frames2)
        ok = np.einsum("pa,pa->p", a_raw, a_raw) > 1e-18  # a direction needs a non-zero step
        self.pair_i, self.pair_k, self.frames2, a_raw = self.pair_i[ok], self.pair_k[ok], self.frames2[ok], a_raw[ok]
        self.n_inner = max(N - 2, 0)
        P = len(self.pair_i)
        self.W = np.zeros((self.n_inner, P))
        if P:
            self.W[self.pair_i - 1, np.arange(P)] = 1.0
            cnt = self.W.sum(axis=1, keepdims=True)
            self.W = np.divide(self.W, cnt, out=np.zeros_like(self.W), where=cnt > 0)
        self.inc = np.zeros((N - 1, P))
        self.inc[self.pair_k, np.arange(P)] = 1.0
        self.centres = bin_centres(cfg.n_bins)
        phi_raw = np.arctan2(a_raw[:, 1], a_raw[:, 0])
        self.raw_soft = self.W @ soft_assign(phi_raw, cfg.n_bins, cfg.kappa)
        self.raw_hard = self.W @ self._onehot(phi_raw)
        self.log_raw_soft = np.log((1 - cfg.eps) * self.raw_soft + cfg.eps / cfg.n_bins)
        self.unit2 = 1e-6  # internal loss unit: mm^2
        # optimisation variables: theta = uv * (s_x, s_y) / 1 mm (tangent-plane millimetres)
        self.var_scale = model.frame.scale / 1e-3
        self.evals = 0

    def _onehot(self, phi: np.ndarray) -> np.ndarray:
        J = self.cfg.n_bins
        idx = np.floor((phi + np.pi) / (2 * np.pi) * J).astype(int) % J
        return np.eye(J)[idx]

    def angles(self, P: np.ndarray) -> np.ndarray:
        d = np.diff(P, axis=0)
        a = np.einsum("pc,pca->pa", d[self.pair_k], self.frames2)
        return np.arctan2(a[:, 1], a[:, 0])

    def kl_terms(self, P: np.ndarray) -> tuple[float, float]:
        """(soft KL sum, exact KL sum) of mapped points P."""
        if not len(self.pair_i):
            return 0.0, 0.0
        phi = self.angles(P)
        soft = self.W @ soft_assign(phi, self.cfg.n_bins, self.cfg.kappa)
        hard = self.W @ self._onehot(phi)
        e = self.cfg.eps
        kl_soft = float(np.sum(kl_divergence(soft, self.raw_soft, e)))
        return kl_soft, float(np.sum(kl_divergence(hard, self.raw_hard, e)))

    def fun_grad(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        self.evals += 1
        cfg = self.cfg
        uv = theta.reshape(-1, 2) / self.var_scale
        P, J = self.model.point_jacobian(uv)
        r = P - self.target
        loss = float(np.sum(r * r))
        dLdP = 2.0 * r
        if cfg.lam > 0 and len(self.pair_i):
            d = np.diff(P, axis=0)
            a = np.einsum("pc,pca->pa", d[self.pair_k], self.frames2)
            r2 = np.einsum("pa,pa->p", a, a) + 1e-18
            phi = np.arctan2(a[:, 1], a[:, 0])
            diff = phi[:, None] - self.centres
            logits = cfg.kappa * np.cos(diff)
            logits -= logits.max(axis=1, keepdims=True)
            S = np.exp(logits)
            S /= S.sum(axis=1, keepdims=True)
            e = cfg.eps
            Hs = (1 - e) * (self.W @ S) + e / cfg.n_bins
            logHs = np.log(Hs)
            loss += cfg.lam * float(np.sum(Hs * (logHs - self.log_raw_soft)))
            G = logHs - self.log_raw_soft + 1.0  # dKL/dHs
            dS = (1 - e) * (self.W.T @ G)  # (Pp, J)
            g = -cfg.kappa * np.sin(diff)
            gbar = np.sum(S * g, axis=1, keepdims=True)
            dphi = np.sum(dS * S * (g - gbar), axis=1)
            da = (dphi / r2)[:, None] * np.stack([-a[:, 1], a[:, 0]], axis=1)
            dd = self.inc @ np.einsum("pca,pa->pc", self.frames2, da)  # (N-1, 3)
            dLdP[1:] += cfg.lam * dd
            dLdP[:-1] -= cfg.lam * dd
        grad = (np.einsum("nca,nc->na", J, dLdP) / self.var_scale).ravel()
        return loss / self.unit2, grad / self.unit2


class SimilarityMapper:
    """Maps intent segments onto a :class:`SurfaceModel` by eq. (joint_loss)."""

    def __init__(self, model: SurfaceModel, config: MappingConfig | None = None):
        self.model = model
        self.config = config or MappingConfig()
        self.config.validate("MappingConfig")
        if self.config.orientation != "predicted" and not model.has_orientations:
            raise MappingError("the surface model has no demonstration orientations; use orientation='predicted'")

    def _check(self, positions: np.ndarray, quats: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        p = np.asarray(positions, float)
        if p.ndim != 2 or p.shape[1] != 3:
            raise MappingError(f"intents: expected positions of shape (N, 3), got {p.shape}")
        if len(p) < 2:
            raise MappingError(f"intents: a segment needs at least two points, got {len(p)}")
        if not np.all(np.isfinite(p)):
            bad = np.where(~np.all(np.isfinite(p), axis=1))[0].tolist()
            raise MappingError(f"intents: positions contain NaN or inf (rows {bad})")
        q = None
        if quats is not None:
            q = np.asarray(quats, float)
            if q.shape != (len(p), 4):
                raise MappingError(f"intents: expected quaternions of shape ({len(p)}, 4), got {q.shape}")
            if not np.all(np.isfinite(q)):
                raise MappingError("intents: quaternions contain NaN or inf")
            try:
                q = Q.make_continuous(Q.normalize(q))
            except Q.QuaternionError as exc:
                raise MappingError(f"intents: {exc}") from exc
        if self.config.orientation != "prior" and q is None:
            raise MappingError(f"orientation='{self.config.orientation}' needs predicted quaternions")
        return p, q

    def _initial_uv(self, p: np.ndarray, previous: MappingResult | None) -> np.ndarray:
        uv0 = self.model.to_uv(p)
        if previous is not None and len(previous.intents):
            d, idx = cKDTree(previous.intents).query(p)
            near = d <= self.config.previous_radius
            uv0[near] = previous.uv[idx[near]]
        return uv0

    def map(self, positions: np.ndarray, quats: np.ndarray | None = None,
            previous: MappingResult | None = None) -> MappingResult:
        """Map one intent segment (positions (N, 3) world m, optional quats (N, 4)).

        ``previous``: the last segment's result, used to warm-start the projection.

        Raises:
            MappingError: NaN/inf, fewer than two points, or wrong shapes.
        """
        cfg = self.config
        p, q = self._check(positions, quats)
        proj = self.model.project(p, uv0=self._initial_uv(p, previous))
        frames = proj.frame
        prob = _Problem(self.model, p, frames, cfg)
        _, kl_init = prob.kl_terms(proj.point)
        uv = proj.uv
        iterations, converged = 0, True
        if cfg.lam > 0 and len(prob.pair_i):
            res = minimize(prob.fun_grad, (proj.uv * prob.var_scale).ravel(), jac=True, method="L-BFGS-B",
                           options=dict(maxiter=cfg.max_iter, gtol=cfg.gtol, ftol=cfg.ftol, maxcor=20))
            uv = res.x.reshape(-1, 2) / prob.var_scale
            iterations, converged = int(res.nit), bool(res.success)
        P, _, normals, _ = self.model.geometry(uv) if iterations else (proj.point, None, proj.normal, None)
        kl_soft, kl_exact = prob.kl_terms(P)
        loss = float(np.sum((P - p) ** 2)) + cfg.lam * kl_soft
        prior = None
        if cfg.orientation != "predicted":
            prior = self.model.orientation(P)
        if cfg.orientation == "prior":
            quat = prior
        elif cfg.orientation == "predicted":
            quat = q
        else:
            quat = Q.slerp(prior, q, cfg.blend)
        mid = len(p) // 2
        kl_global = _global_kl(P, p, frames[mid], cfg)
        return MappingResult(
            positions=P, quats=Q.make_continuous(quat, reference=None if q is None else q[0]), uv=uv,
            normals=normals, intents=p,
            residual=np.linalg.norm(P - p, axis=1), surface_offset=proj.distance, kl_soft=kl_soft,
            kl_exact=kl_exact, kl_exact_initial=kl_init, kl_global=kl_global, loss=loss,
            iterations=iterations, converged=converged,
            in_domain=self.model.in_domain(uv) if iterations else proj.in_domain)


def _global_kl(P: np.ndarray, raw: np.ndarray, frame: np.ndarray, cfg: MappingConfig) -> float:
    """Exact KL of the whole segment's direction histograms (eq. P^(j)) in one tangent frame."""
    hs = exact_histogram(direction_angles(np.diff(P, axis=0), frame), cfg.n_bins)
    hr = exact_histogram(direction_angles(np.diff(raw, axis=0), frame), cfg.n_bins)
    return float(kl_divergence(hs, hr, cfg.eps))
