"""SurfaceModel: the encoded task surface of Section II-B plus the orientation prior of III-A.

A surface point is ``P(u, v) = o + s_x u e_x + s_y v e_y + S(u, v) e_z`` with the frame of
eq. (uvparam) (:mod:`scp_wbc.surface.frame`) and the kernel height function of
eq. (surface_state) (:mod:`scp_wbc.surface.kernel_surface`). Everything is in world metres.

Input handling: demonstration quaternions are normalised (non-unit input is accepted and
documented as such); empty, collinear or non-finite points raise :class:`SurfaceFitError`.
Queries outside the demonstrated region are reported: :meth:`SurfaceModel.in_domain` flags
them (distance in the tangent plane to the nearest demonstration point larger than
``domain_radius``), and with ``outside="raise"`` :meth:`SurfaceModel.check_domain` (called by
:meth:`project`) raises :class:`OutsideDomainError`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from scp_wbc import quaternion as Q
from scp_wbc.config import ConfigError, check_range, from_dict, to_dict
from scp_wbc.surface.frame import SurfaceFitError, SurfaceFrame, fit_frame
from scp_wbc.surface.kernel_surface import KernelSurface, fit_kernel_surface
from scp_wbc.surface.orientation import OrientationPrior


class OutsideDomainError(ValueError):
    """A query lies farther from the demonstrated region than the model's ``domain_radius``."""


@dataclass
class SurfaceConfig:
    """Fit settings of the surface encoding (Section II-B, eq. surface_state / weighted_orientation).

    grid: kernel grid (N, M) over the demonstrated [-1, 1]^2 (u, v) box.
    bandwidth_factor: kernel std as a multiple of the (geometric-mean) grid spacing.
    ridge: relative ridge penalty of the weight fit.
    local_model: "linear" (LWR local linear model per kernel) | "constant" (eq. surface_state as printed).
    fit: "joint" (all local models by one ridge LS) | "local" (classical independent LWR).
    k_neighbours, d: K and normalisation distance d (m) of eq. (weighted_orientation); d None -> adaptive.
    domain_radius: m; points farther (tangent-plane distance) from every demo point are "outside".
    outside: "flag" (report only) | "raise" (projection raises OutsideDomainError).
    projection_iterations, projection_tol: Gauss-Newton closest-point settings (tol in (u, v) units).
    """

    grid: tuple[int, int] = (12, 12)
    bandwidth_factor: float = 1.0
    ridge: float = 1e-3
    local_model: Literal["linear", "constant"] = "linear"
    fit: Literal["joint", "local"] = "joint"
    k_neighbours: int = 8
    d: float | None = None
    domain_radius: float = 0.03
    outside: Literal["flag", "raise"] = "flag"
    projection_iterations: int = 20
    projection_tol: float = 1e-10

    def validate(self, source: str) -> None:
        for i, n in enumerate(self.grid):
            if n < 2 or n > 200:
                raise ConfigError(f"{source}: key 'grid[{i}]': expected an integer in [2, 200], got {n}")
        check_range(source, "bandwidth_factor", self.bandwidth_factor, 0.05, 10.0)
        check_range(source, "ridge", self.ridge, 0.0, 1.0)
        check_range(source, "k_neighbours", self.k_neighbours, 1, 1000)
        if self.d is not None:
            check_range(source, "d", self.d, 1e-6, 100.0)
        check_range(source, "domain_radius", self.domain_radius, 0.0, 100.0)
        check_range(source, "projection_iterations", self.projection_iterations, 1, 1000)


@dataclass
class Projection:
    """Closest points on S: (u, v) (..., 2), point (..., 3), normal (..., 3), signed distance (...,)
    (m, + on the free side), ``in_domain`` (...,) bool, Newton ``iterations`` and the tangent
    ``frame`` (..., 3, 3) at the closest point."""

    uv: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    distance: np.ndarray
    in_domain: np.ndarray
    iterations: int
    frame: np.ndarray | None = None


@dataclass(eq=False)
class SurfaceModel:
    """Encoded surface (frame + kernel height function) with demo data for the orientation prior."""

    config: SurfaceConfig
    frame: SurfaceFrame
    kernels: KernelSurface
    demo_points: np.ndarray
    demo_quats: np.ndarray | None = None
    _prior: OrientationPrior | None = field(default=None, repr=False)
    _uv_tree: cKDTree | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        uv = self.frame.to_uv(self.demo_points)
        self._uv_tree = cKDTree(uv * self.frame.scale)
        if self.demo_quats is not None:
            self._prior = OrientationPrior(self.demo_points, self.demo_quats, self.config.k_neighbours, self.config.d)

    # ---- fitting -------------------------------------------------------------------------------
    @classmethod
    def fit(cls, points: np.ndarray, quats: np.ndarray | None = None, config: SurfaceConfig | None = None,
            normal_hint: np.ndarray | None = None) -> "SurfaceModel":
        """Fit from demonstration contact data D = {(p_i, q_i)}.

        Args:
            points: (M, 3) tool contact points, world m.
            quats: optional (M, 4) tool orientations (w, x, y, z), normalised here. When given and
                ``normal_hint`` is None, ``e_z`` is oriented along ``-mean(tool z axis)`` (the tool's
                +z points into the surface, so the free side is opposite).
            config: fit settings (default :class:`SurfaceConfig`).
            normal_hint: free-side direction (world) for orienting ``e_z``.

        Raises:
            SurfaceFitError: empty, collinear, non-finite points or mismatched quaternions.
        """
        cfg = config or SurfaceConfig()
        cfg.validate("SurfaceConfig")
        p = np.asarray(points, float)
        q = None
        if quats is not None:
            q = np.asarray(quats, float)
            if p.ndim != 2 or q.shape != (len(p), 4):
                raise SurfaceFitError(f"demonstration quaternions: expected shape ({len(p)}, 4), got {q.shape}")
            try:
                q = Q.make_continuous(Q.normalize(q))
            except Q.QuaternionError as exc:
                raise SurfaceFitError(f"demonstration quaternions: {exc}") from exc
            if normal_hint is None:
                tool_z = Q.rotate(q, np.array([0.0, 0.0, 1.0]))
                normal_hint = -tool_z.mean(axis=0)
        frame = fit_frame(p, normal_hint)
        uvh = frame.to_uvh(p)
        ks = fit_kernel_surface(uvh[:, :2], uvh[:, 2], cfg.grid[0], cfg.grid[1], cfg.bandwidth_factor,
                                cfg.ridge, cfg.local_model, cfg.fit)
        return cls(cfg, frame, ks, p.copy(), q)

    # ---- evaluation ----------------------------------------------------------------------------
    def to_uv(self, p: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> (u, v) by eq. (uvparam)."""
        return self.frame.to_uv(p)

    def height(self, uv: np.ndarray) -> np.ndarray:
        """S(u, v) (...,) m, eq. (surface_state)."""
        return self.kernels.evaluate(np.asarray(uv, float))

    def height_grad(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """S (...,) and its analytic gradient (dS/du, dS/dv) (..., 2) (m per unit u, v)."""
        return self.kernels.evaluate(np.asarray(uv, float), grad=True)

    def point(self, uv: np.ndarray) -> np.ndarray:
        """Surface point(s) ``o + s_x u e_x + s_y v e_y + S e_z`` (..., 3), world m."""
        uv = np.asarray(uv, float)
        return self.frame.to_world(uv[..., 0], uv[..., 1], self.height(uv))

    def point_jacobian(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Surface point(s) (..., 3) and dP/d(u, v) (..., 3, 2)."""
        uv = np.asarray(uv, float)
        S, g = self.height_grad(uv)
        P = self.frame.to_world(uv[..., 0], uv[..., 1], S)
        ax, sc = self.frame.axes, self.frame.scale
        Ju = sc[0] * ax[:, 0] + g[..., :1] * ax[:, 2]
        Jv = sc[1] * ax[:, 1] + g[..., 1:] * ax[:, 2]
        return P, np.stack([Ju, Jv], axis=-1)

    def normal(self, uv: np.ndarray) -> np.ndarray:
        """Unit free-side normal(s) (..., 3): ``(-S_u/s_x, -S_v/s_y, 1)`` in the frame, normalised."""
        _, g = self.height_grad(uv)
        sc = self.frame.scale
        n_loc = np.concatenate([-g[..., :1] / sc[0], -g[..., 1:] / sc[1], np.ones_like(g[..., :1])], axis=-1)
        n_loc /= np.linalg.norm(n_loc, axis=-1, keepdims=True)
        return n_loc @ self.frame.axes.T

    def tangent_frame(self, uv: np.ndarray) -> np.ndarray:
        """Rotation(s) (..., 3, 3) with columns ``t_x`` (along dP/du), ``t_y = n x t_x``, ``n``."""
        _, J = self.point_jacobian(uv)
        n = self.normal(uv)
        tx = J[..., 0]
        tx = tx - np.sum(tx * n, axis=-1, keepdims=True) * n
        tx /= np.linalg.norm(tx, axis=-1, keepdims=True)
        ty = np.cross(n, tx)
        return np.stack([tx, ty, n], axis=-1)

    # ---- domain --------------------------------------------------------------------------------
    @property
    def demo_chart_points(self) -> np.ndarray:
        """(M, 2) demonstrated contact points in the tangent chart, m ((u, v) times the chart scale)."""
        return np.asarray(self._uv_tree.data, float)

    def domain_distance(self, uv: np.ndarray) -> np.ndarray:
        """Tangent-plane distance (m) from (u, v) to the nearest demonstration point."""
        uv = np.asarray(uv, float)
        d, _ = self._uv_tree.query(uv * self.frame.scale)
        return d

    def in_domain(self, uv: np.ndarray) -> np.ndarray:
        """True where (u, v) lies within ``domain_radius`` of the demonstrated region."""
        return self.domain_distance(uv) <= self.config.domain_radius

    def check_domain(self, uv: np.ndarray) -> np.ndarray:
        """:meth:`in_domain`; with ``outside="raise"`` raise :class:`OutsideDomainError` if any is out."""
        inside = self.in_domain(uv)
        if self.config.outside == "raise" and not np.all(inside):
            worst = float(np.max(self.domain_distance(uv)))
            raise OutsideDomainError(
                f"query {worst * 1000:.1f} mm from the demonstrated region (domain_radius "
                f"{self.config.domain_radius * 1000:.1f} mm): the surface model would extrapolate")
        return inside

    # ---- projection ----------------------------------------------------------------------------
    def geometry(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Point (..., 3), dP/d(u, v) (..., 3, 2), normal (..., 3) and tangent frame (..., 3, 3)
        from one kernel evaluation."""
        uv = np.asarray(uv, float)
        S, g = self.height_grad(uv)
        ax, sc = self.frame.axes, self.frame.scale
        P = self.frame.to_world(uv[..., 0], uv[..., 1], S)
        Ju = sc[0] * ax[:, 0] + g[..., :1] * ax[:, 2]
        Jv = sc[1] * ax[:, 1] + g[..., 1:] * ax[:, 2]
        n = np.cross(Ju, Jv)
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        tx = Ju / np.linalg.norm(Ju, axis=-1, keepdims=True)
        return P, np.stack([Ju, Jv], axis=-1), n, np.stack([tx, np.cross(n, tx), n], axis=-1)

    def project(self, p: np.ndarray, uv0: np.ndarray | None = None) -> Projection:
        """Closest point(s) on S of world point(s) ``p`` (..., 3) in (u, v).

        Minimises ``||P(u, v) - p||^2`` from ``uv0`` (default: eq. uvparam of ``p``) by Newton
        steps with the analytic Hessian of S (Gauss-Newton where that Hessian is not positive
        definite). At the solution ``p - P`` is along the normal; the signed distance is
        ``n^T (p - P)``.
        """
        p = np.asarray(p, float)
        if not np.all(np.isfinite(p)):
            raise ValueError("project: point(s) contain NaN or inf")
        uv = self.to_uv(p) if uv0 is None else np.array(uv0, float, copy=True)
        ax, sc = self.frame.axes, self.frame.scale
        it = 0
        for it in range(1, self.config.projection_iterations + 1):
            S, g, Hs = self.kernels.evaluate(uv, hessian=True)
            P = self.frame.to_world(uv[..., 0], uv[..., 1], S)
            Ju = sc[0] * ax[:, 0] + g[..., :1] * ax[:, 2]
            Jv = sc[1] * ax[:, 1] + g[..., 1:] * ax[:, 2]
            J = np.stack([Ju, Jv], axis=-1)
            r = P - p
            JtJ = np.einsum("...ca,...cb->...ab", J, J)
            Jtr = np.einsum("...ca,...c->...a", J, r)
            H = JtJ + (r @ ax[:, 2])[..., None, None] * Hs
            det = H[..., 0, 0] * H[..., 1, 1] - H[..., 0, 1] * H[..., 1, 0]
            pd = (H[..., 0, 0] > 0) & (det > 1e-12 * np.einsum("...aa->...", JtJ) ** 2)
            H = np.where(pd[..., None, None], H, JtJ)
            step = -np.linalg.solve(H, Jtr[..., None])[..., 0]
            uv = uv + step
            size = np.max(np.abs(step))
            # Newton converges quadratically: after a full-Newton step of size e the error is
            # ~e^2, so a step below 0.01 sqrt(tol) already leaves an error far below tol
            tol = self.config.projection_tol
            if size < tol or (np.all(pd) and size < 0.01 * np.sqrt(tol)):
                break
        P, _, n, F = self.geometry(uv)
        dist = np.sum((p - P) * n, axis=-1)
        return Projection(uv, P, n, dist, self.check_domain(uv), it, F)

    # ---- orientation prior ---------------------------------------------------------------------
    @property
    def has_orientations(self) -> bool:
        return self._prior is not None

    def orientation(self, p: np.ndarray) -> np.ndarray:
        """Orientation prior (..., 4) at world point(s) ``p``: weighted Karcher mean of the K
        nearest demonstration orientations, eq. (weighted_orientation)."""
        if self._prior is None:
            raise ValueError("orientation prior: the surface was fitted without demonstration quaternions")
        return self._prior(np.asarray(p, float))

    # ---- persistence ---------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Write an ``.npz`` with the fit's arrays and its configuration (JSON)."""
        arrays = dict(
            origin=self.frame.origin, axes=self.frame.axes, scale=self.frame.scale,
            centres=self.kernels.centres, bandwidth=self.kernels.bandwidth, weights=self.kernels.weights,
            slopes=self.kernels.slopes, demo_points=self.demo_points,
            config=np.array(json.dumps(to_dict(self.config))), schema=np.array("scp-wbc/surface/1"),
        )
        if self.demo_quats is not None:
            arrays["demo_quats"] = self.demo_quats
        with open(path, "wb") as fh:
            np.savez(fh, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> "SurfaceModel":
        """Read a model written by :meth:`save` (config validated strictly)."""
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"{path}: surface model file not found")
        with np.load(path, allow_pickle=False) as z:
            if "schema" not in z or str(z["schema"]) != "scp-wbc/surface/1":
                raise ConfigError(f"{path}: not a scp-wbc surface model")
            cfg = from_dict(SurfaceConfig, json.loads(str(z["config"])), str(path))
            frame = SurfaceFrame(z["origin"], z["axes"], z["scale"])
            ks = KernelSurface(z["centres"], z["bandwidth"], z["weights"], z["slopes"])
            quats = z["demo_quats"] if "demo_quats" in z else None
            return cls(cfg, frame, ks, z["demo_points"], quats)
