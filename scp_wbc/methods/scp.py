"""SCP: intents -> similarity mapping on the demonstrations' surface model -> AL-DMP + Geo-DMP.

Per inference (paper Sections II-A, III):

1. The intents after the take-over time are mapped on the surface model S fitted from the
   demonstrations' contact poses (:class:`scp_wbc.mapping.SimilarityMapper`, eq. joint_loss;
   closest-point projection when the mapper is not available). Intents farther than
   ``free_distance[1]`` from S are approach / lift-off poses and are kept as predicted;
   between ``free_distance[0]`` and ``free_distance[1]`` height and orientation are blended
   in smoothly; closer ones lie on S. Intents near S but outside the demonstrated region (the
   model's ``domain_radius``), where S would extrapolate (past the edge of a board), are pulled
   back (``contain``) onto the convex hull of the demonstrated contact points in the surface's
   (u, v) chart, grown by ``contain_margin``, and mapped there: the tool stays on the surface
   the demonstrations covered; near-surface intents inside that hull are mapped on S. With
   ``contain`` off they are kept as predicted unless ``constrain_outside``.
   With ``lift_force`` set, the policy's predicted normal force (its ``force`` channel, the
   median over each intent and its two neighbours) tells a lift-off from a wipe: an intent
   predicted with less than ``lift_force`` N leaves S by the tighter band ``lift_distance``
   instead of ``free_distance``, so a demonstrated lift of a few cm between stains is executed
   as a lift, while a hovering intent predicted with contact force stays on S.
   With ``lift_time`` set, the tool stays off S at most that long: once ``lift_time`` s have
   passed since it last touched (estimated normal force above ``touch_force``; the episode
   start counts as a touch), every intent is put on S, as the paper's SCP constrains every
   intent, until the tool touches again. A policy that hovers over a surface it takes for
   clean is brought back onto it; a demonstrated lift between stains (at most 3.6 s on the
   three tasks) is shorter than the 4 s the task files allow.
2. Normal (``normal_source``): ``"prior"`` takes the tool axis of the orientation prior of
   eq. (weighted_orientation) at the mapped point (how the demonstrator held the tool against
   the surface), ``"surface"`` the normal of S(u, v); ``"auto"`` (default) is the prior when
   the demonstrations carry orientations. For a tilted blade (squeegee), whose demonstrations
   lean both ways, each demonstration's normal is its tool axis un-leaned by the nominal angle
   (the sign closer to S's normal), averaged over the K nearest demonstrations. S's own normal
   is the less accurate source where the demonstrations cover the surface in sparse lanes. Orientation (``orientation``): ``"aligned"``
   (default) puts the tool axis on that inward normal tilted by the task's nominal blade angle (sign and rotation about the normal
   from the intent), ``"prior"`` takes the orientation prior of eq. (weighted_orientation)
   (the Karcher mean of the neighbouring demonstration orientations), ``"intent"`` keeps the
   policy's. The prior averages demonstrations whose yaw and blade-lean sign follow the
   stroke direction, so on the squeegee task it cancels the lean; ``aligned`` keeps both the
   surface constraint and the intent's free rotation.
3. A PoseDMP learned from the mapped poses starts from the running reference state
   (:mod:`scp_wbc.methods.primitive`).
4. References carry the model's contact frame (point, normal) and the force reference (the
   median normal force of the demonstrations) where the reference lies on S: the controller
   aligns the tool with the normal and regulates the force there. "On S" is judged on the
   reference itself as well as on the mapped intents: force regulation is on wherever the
   intents' contact weight is above 1/2 (with the reference less than ``free_distance[1]``
   above S) or the reference is less than ``free_distance[0]`` above S (or below it), and while the tool touches (estimated force above ``touch_force``)
   it stays on until the reference has risen ``free_distance[0]`` off S, so a lift-off first
   moves the reference away along the normal and only then releases the force. The reference
   (and every mapped intent) is kept at most ``max_depth`` below S, about the tool's
   compression at 1.2 times the force reference.

Re-registration (robustness to a moved surface): with ``reregister`` on, the contact points
the tool actually touched (estimated from the tool pose while the estimated normal force is
above 1 N) re-fit a rigid correction of S, an offset along the normal plus a small tilt, by
least squares on their signed distances to S (:class:`SurfaceCorrection`); the correction
is applied to every later segment. The tool then follows the moved surface, tilt included,
while the policy was trained on poses on S: with ``observe_registered`` the runner gives the
policy the tool pose taken back by the correction onto S (:meth:`SCPMethod.observed_tool_pose`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from scp_wbc import quaternion as qt
from scp_wbc.methods.base import Intents, Method, MethodError, RobotState, Segment
from scp_wbc.methods.primitive import PrimitiveConfig, dmp_segment


@dataclass
class SCPConfig:
    """SCP execution settings (see the module docstring)."""

    orientation: Literal["aligned", "prior", "intent"] = "aligned"
    normal_source: Literal["auto", "prior", "surface"] = "auto"
    free_distance: tuple[float, float] = (0.008, 0.02)  # m
    constrain_outside: bool = False  # map intents outside the demonstrated region too
    contain: bool = True  # pull near-surface intents outside the demonstrated region back into it
    contain_margin: float = 0.005  # m, how far past the demonstrated points' hull the tool may go
    mapper: dict[str, Any] = field(default_factory=dict)  # SimilarityMapper options
    use_mapper: bool = True
    force_ref: float | None = None  # N; None: from the demonstrations
    reregister: bool = True
    reregister_min_points: int = 30
    observe_registered: bool = False  # the policy sees the tool pose taken back by the correction onto S
    max_correction: float = 0.03  # m, largest offset accepted from re-registration
    max_depth: float | None = None  # m below S the reference may reach; None: from the tool's compliance
    touch_force: float = 1.0  # N, estimated normal force above which the tool counts as touching
    approach_speed: float | None = None  # m/s, fastest approach of the reference towards S within approach_band (None: no limit)
    approach_band: float = 0.04  # m above S
    lift_force: float | None = None  # N; predicted force below it marks a lift-off intent (None: off)
    lift_distance: tuple[float, float] = (0.008, 0.02)  # m, free-distance band of lift-off intents
    lift_time: float | None = None  # s off S after which every intent is put on S (None: no limit)
    primitive: PrimitiveConfig = field(default_factory=PrimitiveConfig)

    def validate(self, source: str) -> None:
        from scp_wbc.config import ConfigError, check_range

        for key in ("free_distance", "lift_distance"):
            d0, d1 = getattr(self, key)
            if not 0.0 <= d0 < d1:
                raise ConfigError(f"{source}: key 'scp.{key}': expected 0 <= d0 < d1 (m), got [{d0}, {d1}]")
        if self.lift_force is not None:
            check_range(source, "scp.lift_force", self.lift_force, 0.0, None)
        if self.lift_time is not None:
            check_range(source, "scp.lift_time", self.lift_time, 0.1, None)


class SurfaceCorrection:
    """Small rigid correction of the surface model from touched points.

    Fits ``d(u, v) ~ a + b x + c y`` (m) to the signed distances of the touched points from S,
    where (x, y) are the points' tangent-plane coordinates (m) in the model frame; ridge on
    (b, c) so that a single stroke (points on a line) only fixes the slope along it. The
    corrected surface point is ``P + (a + b x + c y) n`` and the normal is tilted by the
    slopes: ``n' ~ n - b e_x - c e_y`` (normalised).
    """

    def __init__(self, ridge: float = 1e-3) -> None:
        self.ridge = ridge
        self.coef = np.zeros(3)
        self.n_points = 0

    def fit(self, model: Any, points: np.ndarray) -> None:
        pr = model.project(points)
        d = np.asarray(pr.distance, float)
        xy = self._xy(model, points)
        A = np.column_stack([np.ones(len(d)), xy])
        reg = np.diag([1e-9, self.ridge * len(d), self.ridge * len(d)])
        self.coef = np.linalg.solve(A.T @ A + reg, A.T @ d)
        self.n_points = len(d)

    @staticmethod
    def _xy(model: Any, p: np.ndarray) -> np.ndarray:
        fr = model.frame
        rel = np.asarray(p, float) - fr.origin
        return np.stack([rel @ fr.axes[:, 0], rel @ fr.axes[:, 1]], axis=-1)

    def apply(self, model: Any, points: np.ndarray, normals: np.ndarray, raw: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        a, b, c = self.coef
        if not np.any(self.coef):
            return points, normals
        xy = self._xy(model, raw)
        off = a + b * xy[:, 0] + c * xy[:, 1]
        fr = model.frame
        n2 = normals - b * fr.axes[:, 0][None] - c * fr.axes[:, 1][None]
        n2 /= np.linalg.norm(n2, axis=1, keepdims=True)
        return points + off[:, None] * normals, n2

    def to_model(self, model: Any, pose: np.ndarray) -> np.ndarray:
        """A pose (4, 4, world) on the corrected surface taken back onto S as demonstrated:
        moved by ``-(a + b x + c y)`` along S's normal under it and turned by the rotation that
        takes the corrected normal back onto S's. Identity while the correction is zero."""
        pose = np.asarray(pose, float)
        if not np.any(self.coef):
            return pose.copy()
        a, b, c = self.coef
        p = pose[:3, 3]
        n = np.asarray(model.project(p[None]).normal, float).reshape(3)
        xy = self._xy(model, p[None])[0]
        fr = model.frame
        n2 = n - b * fr.axes[:, 0] - c * fr.axes[:, 1]
        n2 /= np.linalg.norm(n2)
        out = pose.copy()
        out[:3, 3] = p - (a + b * xy[0] + c * xy[1]) * n
        out[:3, :3] = _rotation_between(n2, n) @ pose[:3, :3]
        return out


def _rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking unit vector ``u`` onto unit vector ``v`` (not opposite)."""
    axis = np.cross(u, v)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        return np.eye(3)
    return qt.quat_to_matrix(qt.quat_from_rotvec(axis / s * np.arctan2(s, float(u @ v))))


_DEFAULT_DEPTH = 0.006  # m, depth limit below S when the tool's compliance is unknown
_DEEPEST = 0.05  # m: projections deeper than this below S are taken as failed (far outside S)


def tool_depth(tool: Any, force: float) -> float:
    """Compression (m) of the tool's compliant part at ``force`` N, capped at its travel."""
    kind = getattr(tool, "type", "")
    if kind == "sponge":
        from scp_wbc.sim.tools import sponge_force

        spec = tool.sponge
        lo, hi = 0.0, float(spec.travel)
        if float(sponge_force(spec, hi)) <= force:
            return hi
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if float(sponge_force(spec, mid)) < force else (lo, mid)
        return 0.5 * (lo + hi)
    if kind == "squeegee":
        spec = tool.squeegee
        return float(min(max((force - spec.preload) / spec.stiffness, 1e-3), spec.travel))
    return _DEFAULT_DEPTH


def _limit_approach(d: np.ndarray, floor: float, step: float, band: float) -> np.ndarray:
    """Heights ``d`` (K,) m above S raised so that they stay >= ``floor`` and, below ``band``,
    fall by at most ``step`` per sample (infinite heights are left alone)."""
    out = np.maximum(d, floor)
    prev = out[0]
    for k in range(1, len(out)):
        x = out[k]
        if np.isfinite(x) and np.isfinite(prev) and x < prev and prev < band:
            x = max(x, prev - step)
        out[k] = x
        prev = x
    return out


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10 - 15 * x + 6 * x * x)


def _band(d: np.ndarray, band: tuple[float, float]) -> np.ndarray:
    """Free-space weight of heights ``d`` (m) above S in a band [d0, d1] m: 0 below d0, 1 above d1."""
    d0, d1 = band
    return _smoothstep((d - d0) / max(d1 - d0, 1e-9))


def aligned_quats(q_intent: np.ndarray, normals: np.ndarray, tilt: float) -> np.ndarray:
    """Tool orientations with z on ``-n`` tilted by ``|tilt|`` about the tool x axis.

    Keeps the intent's rotation about the normal (its x axis projected on the tangent plane)
    and the sign of its lean about tool x.
    """
    R = qt.quat_to_matrix(q_intent)
    n = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    x = R[:, :, 0] - n * np.sum(R[:, :, 0] * n, axis=1, keepdims=True)
    bad = np.linalg.norm(x, axis=1) < 1e-6
    if np.any(bad):
        alt = np.cross(n[bad], np.array([0.0, 1.0, 0.0]))
        x[bad] = alt
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    z0 = -n
    y0 = np.cross(z0, x)
    R0 = np.stack([x, y0, z0], axis=2)  # columns x, y, z
    if tilt:
        # sign of the intent's lean about its x axis, measured against -n
        m = np.einsum("kji,kj->ki", R, -n)  # -n in the intent's tool frame
        alpha = np.arctan2(m[:, 1], m[:, 2])
        sgn = np.where(alpha >= 0, 1.0, -1.0)
        a = sgn * abs(tilt)
        c, s = np.cos(a), np.sin(a)
        Rx = np.zeros((len(a), 3, 3))
        Rx[:, 0, 0] = 1.0
        Rx[:, 1, 1], Rx[:, 1, 2], Rx[:, 2, 1], Rx[:, 2, 2] = c, -s, s, c
        R0 = R0 @ Rx
    return qt.make_continuous(qt.quat_from_matrix(R0))


class SCPMethod(Method):
    """Surface Constraint Policy execution (see the module docstring)."""

    name = "scp"

    def __init__(self, prior: Any = None, dt: float = 1e-3, config: SCPConfig | None = None,
                 tilt: float | None = None) -> None:
        super().__init__(dt)
        if prior is None:
            raise MethodError("scp needs the demonstrations' surface model (a DemoPrior)")
        self.prior = prior
        self.surface = prior.surface
        self.config = config or SCPConfig()
        self.force_ref = float(self.config.force_ref if self.config.force_ref is not None else prior.force_ref)
        self._tilt = tilt
        self._mapper: Any = None
        self._prev_uv: np.ndarray | None = None
        self.correction = SurfaceCorrection()
        self._n_reg = 0
        self._prev_map: Any = None
        self._hull: Any = None  # convex hull of the demonstrated region, built on first use
        self._last_touch = 0.0  # s, when the tool last touched (or the episode started)
        if self.config.use_mapper:
            from scp_wbc.mapping import MappingConfig, SimilarityMapper

            opts = {"orientation": "prior" if self.config.orientation == "prior" else "predicted",
                    **self.config.mapper}
            self._mapper = SimilarityMapper(self.surface, MappingConfig(**opts))

    def attach(self, loop: Any, stains: Any, seed: int) -> None:
        """Reads the task's nominal blade angle and the tool's compliance (its spec, not the world)."""
        tool = getattr(loop.task, "tool", None)
        if self._tilt is None:
            ang = float(getattr(loop.task.contact, "nominal_angle_deg", 0.0) or 0.0)
            self._tilt = np.radians(ang) if getattr(tool, "type", "") == "squeegee" else 0.0
        if self.config.max_depth is None and tool is not None:
            self._max_depth = tool_depth(tool, 1.2 * self.force_ref)

    @property
    def max_depth(self) -> float:
        """Largest depth (m) of the reference below S."""
        if self.config.max_depth is not None:
            return float(self.config.max_depth)
        return float(getattr(self, "_max_depth", _DEFAULT_DEPTH))

    def reset(self, obs0: Any, robot_state: RobotState, t: float = 0.0) -> None:
        super().reset(obs0, robot_state, t)
        self._prev_map = None
        self.correction = SurfaceCorrection()
        self._n_reg = 0
        self._last_touch = float(t)

    def _grounded(self, robot_state: RobotState, t: float) -> bool:
        """Whether the next intents are all put on S: the tool has been off S for more than
        ``lift_time`` s at time ``t`` (updates the time of the last touch)."""
        if float(robot_state.force_normal) > self.config.touch_force:
            self._last_touch = float(t)
        lt = self.config.lift_time
        return lt is not None and float(t) - self._last_touch > float(lt)

    # ------------------------------------------------------------------ mapping
    def map_intents(self, positions: np.ndarray, quats: np.ndarray, force: np.ndarray | None = None,
                    grounded: bool = False) -> dict[str, np.ndarray]:
        """Intents (N,3)/(N,4) -> mapped positions, quats, normals, contact weight (1 on S).

        ``force`` (N,): the intents' predicted normal force, N (used with ``lift_force``);
        ``grounded``: put every intent on S, whatever its height (see ``lift_time``)."""
        cfg = self.config
        model = self.surface
        prior_q = None
        if self._mapper is not None:
            res = self._mapper.map(positions, quats, previous=self._prev_map)
            self._prev_map = res
            P, N, d = res.positions, res.normals, np.asarray(res.surface_offset, float)
            inside = np.asarray(res.in_domain, bool) if len(res.in_domain) == len(P) else np.ones(len(P), bool)
            if cfg.orientation == "prior":
                prior_q = res.quats
        else:
            proj = model.project(positions)
            P, N, d = np.asarray(proj.point, float), np.asarray(proj.normal, float), np.asarray(proj.distance, float)
            inside = np.asarray(proj.in_domain, bool)
        if grounded:
            d = np.minimum(d, 0.0)  # every intent counts as on S
        if cfg.contain:
            P, N, inside = self._contain(positions, P, N, d, inside)
        src = self._normal_source()
        if src == "prior" and not self._tilt:
            # the demonstrations' tool axis at the mapped point (eq. weighted_orientation), i.e.
            # the normal as the demonstrator held the tool against the surface
            qp = prior_q if prior_q is not None else model.orientation(P)
            N = -qt.quat_to_matrix(qp)[:, :, 2]
            N /= np.linalg.norm(N, axis=1, keepdims=True)
        elif src == "prior":
            N = self._demo_normals(P, N)
        P, N = self.correction.apply(model, P, N, positions)
        w_free = _band(d, cfg.free_distance)
        lifting = self.lift_offs(None if grounded else force, len(d))
        if np.any(lifting):
            w_free = np.where(lifting, np.maximum(w_free, _band(d, cfg.lift_distance)), w_free)
        if not cfg.constrain_outside and not grounded:
            # outside the demonstrated region S is an extrapolation: keep the intent there
            w_free = np.where(inside, w_free, 1.0)
        pos = P + (w_free * np.maximum(d, 0.0))[:, None] * N
        pos = np.where((w_free >= 1.0)[:, None], positions, pos)
        # intents kept as predicted never reach deeper than the tool's compression below S
        d_pos = np.sum((pos - P) * N, axis=1)
        lift = np.where((d_pos < -self.max_depth) & (d_pos > -_DEEPEST), -self.max_depth - d_pos, 0.0)
        pos = pos + lift[:, None] * N
        if cfg.orientation == "aligned":
            q = aligned_quats(quats, N, self._tilt or 0.0)
        elif cfg.orientation == "prior":
            q = prior_q if prior_q is not None else (model.orientation(P) if model.has_orientations else quats)
        else:
            q = quats
        q = qt.make_continuous(qt.normalize(q))
        qi = qt.make_continuous(qt.normalize(quats), reference=q[0])
        # the surface constraint fades out with the height: free-space intents keep their orientation
        q = qt.slerp(q, qi, w_free)
        on_surface = 1.0 - w_free
        return {"positions": pos, "quats": qt.make_continuous(q), "normals": N,
                "contact": on_surface, "distance": d, "lifting": lifting}

    def lift_offs(self, force: np.ndarray | None, n: int) -> np.ndarray:
        """Which of ``n`` intents are lift-offs by their predicted normal force (N,) N: the median
        over each intent and its neighbours below ``lift_force``; none without a force or with
        ``lift_force`` unset, and a non-finite force never counts as a lift."""
        lf = self.config.lift_force
        if lf is None or force is None:
            return np.zeros(n, bool)
        f = np.asarray(force, float).reshape(-1)
        if len(f) != n:
            raise MethodError(f"scp: {len(f)} predicted forces for {n} intents")
        pad = np.concatenate([f[:1], f, f[-1:]])
        med = np.median(np.stack([pad[:-2], pad[1:-1], pad[2:]]), axis=0)
        return np.isfinite(med) & (med < float(lf))

    def _contain(self, positions: np.ndarray, P: np.ndarray, N: np.ndarray, d: np.ndarray, inside: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Surface points and normals of the intents near S (``d < free_distance[1]``) outside the
        demonstrated region, taken as the convex hull of the demonstrated contact points in the
        (u, v) chart: points outside it are moved to the nearest point of the hull grown by
        ``contain_margin`` m (continuous at its border), points inside it count as on S. Returns
        (P, N, inside) updated."""
        near_s = (d < self.config.free_distance[1]) & np.isfinite(d)
        if not np.any(near_s):
            return P, N, inside
        model = self.surface
        scale = model.frame.scale
        hull = self._hull_edges()
        if hull is None:
            return P, N, inside
        a, e, ee, eq = hull  # edge starts (E, 2) m, edge vectors (E, 2), squared lengths (E,), facets
        x = np.asarray(model.to_uv(positions[near_s]), float) * scale  # (K, 2) m
        rel = x[:, None, :] - a[None]  # (K, E, 2)
        tpar = np.clip(np.einsum("ked,ed->ke", rel, e) / ee[None], 0.0, 1.0)
        foot = a[None] + tpar[..., None] * e[None]
        dist = np.linalg.norm(x[:, None, :] - foot, axis=2)
        k = np.argmin(dist, axis=1)
        rows = np.arange(len(x))
        nearest, gap = foot[rows, k], dist[rows, k]
        outside = np.any(x @ eq[:, :2].T + eq[:, 2] > 1e-9, axis=1)  # outward facet normals
        inside_hull = ~outside | (gap <= self.config.contain_margin)
        pull = outside & (gap > self.config.contain_margin)
        idx = np.flatnonzero(near_s)
        if np.any(pull):
            m = self.config.contain_margin
            xc = nearest[pull] + (x[pull] - nearest[pull]) * (m / gap[pull])[:, None]
            uv_in = xc / scale
            P, N = P.copy(), N.copy()
            P[idx[pull]] = np.asarray(model.point(uv_in), float)
            N[idx[pull]] = np.asarray(model.normal(uv_in), float)
        inside = inside.copy()
        inside[idx[inside_hull | pull]] = True
        return P, N, inside

    def _hull_edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """Edges (starts, vectors, squared lengths) and facet equations of the demonstrated points'
        convex hull in the (u, v) chart, m; None when the points span no area."""
        if self._hull is None:
            from scipy.spatial import ConvexHull, QhullError

            pts = self.surface.demo_chart_points
            try:
                h = ConvexHull(pts)
            except (QhullError, ValueError):  # fewer than 3 points, or all on a line
                self._hull = ()
                return None
            v = pts[h.vertices]
            e = np.roll(v, -1, axis=0) - v
            self._hull = (v, e, np.maximum(np.sum(e * e, axis=1), 1e-18), np.asarray(h.equations, float))
        return self._hull or None

    def _normal_source(self) -> str:
        src = self.config.normal_source
        if src == "auto":
            return "prior" if self.surface.has_orientations else "surface"
        return src

    def _demo_normals(self, P: np.ndarray, N_surface: np.ndarray) -> np.ndarray:
        """Normals from the demonstrated orientations of a tilted blade, at points ``P``.

        Each demonstration's tool is leaned by +-tilt about its x axis; of the two axes
        ``-R Rx(-+tilt) e_z`` the one closer to S's normal is that sample's normal. The normal at
        ``P`` is their mean over the K nearest demonstration points, weighted by
        ``(d - ||P - p_i||) / d`` as eq. (weighted_orientation).
        """
        from scipy.spatial import cKDTree

        model = self.surface
        if getattr(self, "_dn", None) is None:
            pts = np.asarray(model.demo_points, float)
            R = qt.quat_to_matrix(model.demo_quats)
            ns_demo = np.asarray(model.normal(model.to_uv(pts)), float)
            t = float(self._tilt)
            cands = []
            for sgn in (1.0, -1.0):
                a = sgn * t
                # tool axis leaned by a about x: -n in tool frame is (0, sin a, cos a)
                cands.append(-(R[:, :, 1] * np.sin(a) + R[:, :, 2] * np.cos(a)))
            pick = np.sum(cands[0] * ns_demo, axis=1) >= np.sum(cands[1] * ns_demo, axis=1)
            n_demo = np.where(pick[:, None], cands[0], cands[1])
            self._dn = (cKDTree(pts), pts, n_demo / np.linalg.norm(n_demo, axis=1, keepdims=True))
        tree, pts, n_demo = self._dn
        k = min(int(model.config.k_neighbours), len(pts))
        dist, idx = tree.query(P, k=k)
        dist, idx = dist.reshape(len(P), -1), idx.reshape(len(P), -1)
        d = dist.max(axis=1, keepdims=True) * 1.0001 + 1e-9
        w = (d - dist) / d
        n = np.einsum("pk,pkc->pc", w, n_demo[idx])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        return n

    def reference_distance(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distance (m, + free side) of points (K,3) from the corrected S, S's normal there
        (K,3) and whether the distance is trustworthy (inside the demonstrated region)."""
        pr = self.surface.project(positions)
        P = np.asarray(pr.point, float)
        Ns = np.asarray(pr.normal, float)
        P, Ns = self.correction.apply(self.surface, P, Ns, positions)
        d = np.sum((positions - P) * Ns, axis=1)
        return d, Ns, np.asarray(pr.in_domain, bool)

    def _contact_along(self, seg: Segment, ts: np.ndarray, w: np.ndarray, robot_state: RobotState,
                       lifting: np.ndarray | None = None) -> np.ndarray:
        """Force-regulation flag (K,) of a segment; pushes the reference up to ``max_depth`` below S.

        On where the intents' contact weight ``w`` (K,) is above 1/2 and the reference is less
        than ``free_distance[1]`` above S, or the reference is within ``free_distance[0]`` above
        S (or below it); while the tool touches, on from the start until the reference first
        rises ``free_distance[0]`` off S. Where ``lifting`` (K,) bool, the lift-off band
        ``lift_distance`` takes the place of ``free_distance``. Sets ``seg.surface_points``, the
        point of S under each sample of the reference.
        """
        K = len(seg)
        sub = np.unique(np.concatenate([np.arange(0, K, 20), [K - 1]]))
        d, Ns, inside = self.reference_distance(seg.positions[sub])
        touching = float(robot_state.force_normal) > self.config.touch_force
        valid = (inside | touching) & (d > -_DEEPEST)
        d_on = np.full(len(sub), float(self.config.free_distance[0]))
        d_far = np.full(len(sub), float(self.config.free_distance[1]))
        if lifting is not None and np.any(lifting):
            ls = np.asarray(lifting, bool)[sub]
            d_on = np.where(ls, float(self.config.lift_distance[0]), d_on)
            d_far = np.where(ls, float(self.config.lift_distance[1]), d_far)
        # the reference never deeper than the tool's compression below S, and it approaches S
        # no faster than approach_speed (a touch-down, not an impact)
        ks = ts[sub]
        d_dense = np.interp(ts, ks, np.where(valid, d, np.inf))
        step = np.inf if self.config.approach_speed is None else self.config.approach_speed * self.dt
        lim = _limit_approach(d_dense, -self.max_depth, step, self.config.approach_band)
        fin = np.isfinite(d_dense)
        up = np.zeros(K)
        up[fin] = lim[fin] - d_dense[fin]
        if np.any(up > 0):
            n_up = np.stack([np.interp(ts, ks, Ns[:, i]) for i in range(3)], axis=1)
            n_up /= np.maximum(np.linalg.norm(n_up, axis=1, keepdims=True), 1e-12)
            seg.positions = seg.positions + up[:, None] * n_up
            d = d + up[sub]
        # the point of S under the reference: the controller's contact frame, from which its
        # approach limit measures the tool's height. Outside the demonstrated region S is
        # extrapolated, but it is still a far better guess of the surface than the reference
        # (which may hover there); only where the projection failed does the reference stand in
        P_sub = np.where(np.isfinite(d)[:, None], seg.positions[sub] - d[:, None] * Ns, np.nan)
        P_dense = np.stack([np.interp(ts, ks, P_sub[:, i]) for i in range(3)], axis=1)
        seg.surface_points = np.where(np.isfinite(P_dense), P_dense, seg.positions)
        near = np.interp(ts, ts[sub], (valid & (d < d_on)).astype(float)) > 0.5
        off = np.interp(ts, ts[sub], (valid & (d >= d_on)).astype(float)) > 0.5
        far = np.interp(ts, ts[sub], (valid & (d >= d_far)).astype(float)) > 0.5
        # intents on S while the reference is still far above it (it lags behind them) do not
        # switch force regulation on in free space
        contact = ((w > 0.5) & ~far) | near
        if touching:
            lifted = np.flatnonzero(off & (w <= 0.5))
            end = int(lifted[0]) if len(lifted) else K
            contact[:end] = True
        return contact

    def _maybe_reregister(self, robot_state: RobotState) -> None:
        cfg = self.config
        pts = robot_state.contact_points
        if not cfg.reregister or pts is None or len(pts) < cfg.reregister_min_points:
            return
        if len(pts) < self._n_reg + 10:
            return
        corr = SurfaceCorrection(self.correction.ridge)
        corr.fit(self.surface, np.asarray(pts, float))
        if abs(corr.coef[0]) <= cfg.max_correction:
            self.correction = corr
            self._n_reg = len(pts)

    def observed_tool_pose(self, pose: np.ndarray) -> np.ndarray:
        """With ``observe_registered``, the tool pose taken back by the surface correction onto S
        as demonstrated (:meth:`SurfaceCorrection.to_model`): on a moved surface the policy then
        sees the tool where the demonstrations had it relative to the surface, not 2 deg and a
        few mm off every pose it was trained on."""
        if not self.config.observe_registered:
            return pose
        return self.correction.to_model(self.surface, pose)

    # ------------------------------------------------------------------ planning
    def plan(self, intents: Intents, robot_state: RobotState, t: float) -> Segment:
        t0 = time.perf_counter()
        self._maybe_reregister(robot_state)
        keep = intents.times > t + 1e-3
        if keep.sum() < 2:
            keep[-2:] = True
        force = None if intents.force is None else np.asarray(intents.force, float)[keep]
        grounded = self._grounded(robot_state, t)
        m = self.map_intents(intents.positions[keep], intents.quats[keep], force, grounded)
        t1 = time.perf_counter()
        start = self.reference_state(t)
        seg = dmp_segment(intents.times[keep], m["positions"], m["quats"], t, start, self.dt, self.config.primitive)
        t2 = time.perf_counter()
        # contact frame and force along the reference: the mapped points' normals and contact
        # weights interpolated in time between the intents (the reference follows them)
        ts = seg.t0 + self.dt * np.arange(len(seg))
        tk = intents.times[keep]
        w = np.interp(ts, tk, m["contact"])
        N = np.stack([np.interp(ts, tk, m["normals"][:, i]) for i in range(3)], axis=1)
        seg.normals = N / np.linalg.norm(N, axis=1, keepdims=True)
        lifting = np.interp(ts, tk, m["lifting"].astype(float)) > 0.5 if np.any(m["lifting"]) else None
        seg.contact = self._contact_along(seg, ts, w, robot_state, lifting)
        seg.force = np.where(seg.contact, self.force_ref, np.nan)
        seg.intents = intents
        seg.mapped_positions = m["positions"]
        seg.info["timing"] = {"mapping": t1 - t0, "dmp_fit": t2 - t1, "contact_frame": time.perf_counter() - t2}
        seg.info["correction"] = self.correction.coef.tolist()
        seg.info["grounded"] = grounded
        return self.queue(seg)
