"""Stains on a task surface: generation, cell grid, removal under valid contact, safety events.

Stains live on the surface's local ``(x, y)`` rectangle (``x`` in ``[-a/2, a/2]``, ``y`` in
``[-b/2, b/2]``, m). A :class:`StainField` rasterises them into square cells (``cell_size``
m, e.g. 5 mm); a cell is removed only when the tool wipes over it with *valid* contact
(see :meth:`StainField.update`). Over-force, a robot link touching the surface and a joint at
its limit are *unsafe events* (:class:`SafetyMonitor`).

Shapes (marker traces of random shape and position, seeded):

- ``stroke``: a smooth quadratic Bezier curve of a given trace width;
- ``blob``: a filled rotated ellipse;
- ``scribble``: a zig-zag polyline (several short random segments) of a given width.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, Sequence

import numpy as np

from scp_wbc.config import ConfigError, check_range

StainKind = Literal["stroke", "blob", "scribble"]


class StainError(ConfigError):
    """A stain specification is invalid or places stains outside the surface."""


# --------------------------------------------------------------------------------------------
# Specification (embedded in task files under ``stains:``)
# --------------------------------------------------------------------------------------------


@dataclass
class StainShape:
    """One explicit stain in surface-local coordinates (m).

    ``stroke`` / ``scribble``: ``points`` is the polyline (>= 2 points), ``width`` the trace
    width. ``blob``: ``points[0]`` is the centre, ``radii`` the ellipse semi-axes and
    ``angle_deg`` the rotation of the first axis from local x. ``passes``: valid wiping strokes
    needed to remove a cell of this stain (dried marker may need more than one).
    """

    kind: StainKind
    points: list[tuple[float, float]]
    width: float = 0.02
    radii: tuple[float, float] = (0.03, 0.02)
    angle_deg: float = 0.0
    passes: int = 1

    def validate(self, source: str) -> None:
        if not self.points:
            raise StainError(f"{source}: key 'stains.layout.points': expected at least one point")
        if self.kind != "blob" and len(self.points) < 2:
            raise StainError(f"{source}: key 'stains.layout.points': a {self.kind} needs >= 2 points")
        check_range(source, "stains.layout.width", self.width, 1e-3, 0.5)
        check_range(source, "stains.layout.passes", self.passes, 1, 10)
        for i, r in enumerate(self.radii):
            check_range(source, f"stains.layout.radii[{i}]", r, 1e-3, 1.0)

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "points": [[float(x), float(y)] for x, y in self.points],
                "width": float(self.width), "radii": [float(r) for r in self.radii],
                "angle_deg": float(self.angle_deg), "passes": int(self.passes)}

    @staticmethod
    def from_json(d: dict[str, Any]) -> "StainShape":
        return StainShape(kind=d["kind"], points=[tuple(p) for p in d["points"]], width=float(d["width"]),
                          radii=tuple(d["radii"]), angle_deg=float(d["angle_deg"]), passes=int(d.get("passes", 1)))

    def extent(self) -> tuple[float, float, float, float]:
        """Axis-aligned bounding box ``(x_min, x_max, y_min, y_max)`` of the stain, m."""
        p = np.asarray(self.points, float)
        if self.kind == "blob":
            r = float(max(self.radii))
            c = p[0]
            return c[0] - r, c[0] + r, c[1] - r, c[1] + r
        h = self.width / 2
        return p[:, 0].min() - h, p[:, 0].max() + h, p[:, 1].min() - h, p[:, 1].max() + h


@dataclass
class StainSpec:
    """How stains are generated on a task surface (task file section ``stains:``).

    Attributes:
        count: (min, max) number of stains per layout (inclusive).
        kinds: shapes to draw from.
        region: ``(x_min, x_max, y_min, y_max)`` local rectangle (m) where stains may lie;
            ``None`` = the whole surface minus ``margin``. Must lie inside the surface.
        margin: distance (m) kept from the surface border when ``region`` is ``None``.
        cell_size: side of a stain cell (m).
        width: (min, max) trace width of strokes and scribbles (m).
        length: (min, max) length of a stroke / extent of a scribble (m).
        blob_radius: (min, max) semi-axis of blobs (m).
        color: RGB in [0, 1] used to draw the stains.
        passes: (min, max) valid wiping strokes needed to remove a stain (drawn per stain).
        layout: explicit stains (fixed layout); when given, no random stains are drawn.
    """

    count: tuple[int, int] = (1, 3)
    kinds: list[StainKind] = field(default_factory=lambda: ["stroke", "blob", "scribble"])
    region: tuple[float, float, float, float] | None = None
    margin: float = 0.05
    cell_size: float = 0.005
    width: tuple[float, float] = (0.012, 0.025)
    length: tuple[float, float] = (0.06, 0.16)
    blob_radius: tuple[float, float] = (0.015, 0.035)
    color: tuple[float, float, float] = (0.10, 0.15, 0.75)
    passes: tuple[int, int] = (1, 2)
    layout: list[StainShape] | None = None

    def validate(self, source: str) -> None:
        if self.count[0] < 1 or self.count[1] < self.count[0] or self.count[1] > 50:
            raise StainError(f"{source}: key 'stains.count': expected 1 <= min <= max <= 50, got {self.count}")
        if not self.kinds:
            raise StainError(f"{source}: key 'stains.kinds': expected at least one kind")
        check_range(source, "stains.margin", self.margin, 0.0, 10.0)
        check_range(source, "stains.cell_size", self.cell_size, 1e-3, 0.05)
        for key in ("width", "length", "blob_radius"):
            lo, hi = getattr(self, key)
            if not (0 < lo <= hi):
                raise StainError(f"{source}: key 'stains.{key}': expected 0 < min <= max, got {(lo, hi)}")
        if not (1 <= self.passes[0] <= self.passes[1] <= 10):
            raise StainError(f"{source}: key 'stains.passes': expected 1 <= min <= max <= 10, got {self.passes}")
        for i, c in enumerate(self.color):
            check_range(source, f"stains.color[{i}]", c, 0.0, 1.0)
        if self.region is not None:
            x0, x1, y0, y1 = self.region
            if not (x0 < x1 and y0 < y1):
                raise StainError(f"{source}: key 'stains.region': expected x_min < x_max and y_min < y_max, "
                                 f"got {self.region}")
        for s in self.layout or []:
            s.validate(source)

    def placement_region(self, size: tuple[float, float], source: str = "") -> tuple[float, float, float, float]:
        """The local rectangle where stains are placed, checked against the surface ``size`` (a, b).

        Raises:
            StainError: the region (or the explicit layout) leaves the surface, or is too small.
        """
        a, b = float(size[0]), float(size[1])
        where = f"{source}: " if source else ""
        if self.region is None:
            x0, x1, y0, y1 = -a / 2 + self.margin, a / 2 - self.margin, -b / 2 + self.margin, b / 2 - self.margin
            if x1 - x0 < 2 * self.cell_size or y1 - y0 < 2 * self.cell_size:
                raise StainError(f"{where}key 'stains.margin': margin {self.margin} m leaves no room on a "
                                 f"{a} x {b} m surface")
        else:
            x0, x1, y0, y1 = (float(v) for v in self.region)
            eps = 1e-9
            if x0 < -a / 2 - eps or x1 > a / 2 + eps or y0 < -b / 2 - eps or y1 > b / 2 + eps:
                raise StainError(f"{where}key 'stains.region': {self.region} lies outside the surface "
                                 f"rectangle x in [{-a/2:g}, {a/2:g}], y in [{-b/2:g}, {b/2:g}] (m)")
        for i, s in enumerate(self.layout or []):
            ex = s.extent()
            if ex[0] < -a / 2 or ex[1] > a / 2 or ex[2] < -b / 2 or ex[3] > b / 2:
                raise StainError(f"{where}key 'stains.layout[{i}]': stain extent {tuple(round(v, 4) for v in ex)} "
                                 f"lies outside the surface rectangle x in [{-a/2:g}, {a/2:g}], "
                                 f"y in [{-b/2:g}, {b/2:g}] (m)")
        return x0, x1, y0, y1


# --------------------------------------------------------------------------------------------
# Generation
# --------------------------------------------------------------------------------------------


def _bezier(p0, p1, p2, n: int = 24) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - t) ** 2 * p0 + 2 * (1 - t) * t * p1 + t ** 2 * p2


def _random_shape(kind: str, spec: StainSpec, rng: np.random.Generator) -> StainShape:
    if kind == "blob":
        r = rng.uniform(*spec.blob_radius, size=2)
        return StainShape("blob", [(0.0, 0.0)], radii=(float(r[0]), float(r[1])),
                          angle_deg=float(rng.uniform(0, 180)))
    width = float(rng.uniform(*spec.width))
    length = float(rng.uniform(*spec.length))
    theta = rng.uniform(0, np.pi)
    d = np.array([np.cos(theta), np.sin(theta)])
    nrm = np.array([-d[1], d[0]])
    if kind == "stroke":
        p0, p2 = -d * length / 2, d * length / 2
        p1 = nrm * rng.uniform(-0.3, 0.3) * length
        pts = _bezier(p0, p1, p2)
    else:  # scribble: zig-zag across a band along d
        k = int(rng.integers(4, 8))
        s = np.linspace(-length / 2, length / 2, k)
        amp = rng.uniform(0.15, 0.35) * length
        off = amp * np.where(np.arange(k) % 2 == 0, 1.0, -1.0) * rng.uniform(0.6, 1.0, size=k)
        pts = s[:, None] * d + off[:, None] * nrm
    return StainShape(kind, [tuple(map(float, p)) for p in pts], width=width)  # type: ignore[arg-type]


def _translate(s: StainShape, dx: float, dy: float) -> StainShape:
    return StainShape(s.kind, [(x + dx, y + dy) for x, y in s.points], s.width, s.radii, s.angle_deg, s.passes)


def generate_stains(spec: StainSpec, size: tuple[float, float], rng: np.random.Generator | int,
                    source: str = "") -> list[StainShape]:
    """Draw a seeded stain layout on a surface of ``size`` (a, b) m; returns local shapes.

    Every stain lies entirely inside :meth:`StainSpec.placement_region`. With an explicit
    ``spec.layout`` that layout is returned (after checking it fits).

    Raises:
        StainError: the spec places stains outside the surface, or a stain cannot fit the region.
    """
    rng = np.random.default_rng(rng)
    x0, x1, y0, y1 = spec.placement_region(size, source)
    if spec.layout:
        return list(spec.layout)
    n = int(rng.integers(spec.count[0], spec.count[1] + 1))
    out: list[StainShape] = []
    for _ in range(n):
        kind = str(rng.choice(spec.kinds))
        for _attempt in range(50):
            s = _random_shape(kind, spec, rng)
            ex = s.extent()
            w, h = ex[1] - ex[0], ex[3] - ex[2]
            if w <= x1 - x0 and h <= y1 - y0:
                break
        else:
            raise StainError(f"{source}: key 'stains': a {kind} of the given size does not fit the region "
                             f"{(x0, x1, y0, y1)}")
        cx = rng.uniform(x0 - ex[0], x1 - ex[1])
        cy = rng.uniform(y0 - ex[2], y1 - ex[3])
        s.passes = int(rng.integers(spec.passes[0], spec.passes[1] + 1))
        out.append(_translate(s, cx, cy))
    return out


def layout_to_json(shapes: Sequence[StainShape]) -> list[dict[str, Any]]:
    """JSON form of a stain layout (for dataset metadata and results)."""
    return [s.to_json() for s in shapes]


def layout_from_json(data: Sequence[dict[str, Any]]) -> list[StainShape]:
    """Inverse of :func:`layout_to_json`."""
    return [StainShape.from_json(d) for d in data]


# --------------------------------------------------------------------------------------------
# Cells and removal
# --------------------------------------------------------------------------------------------


def _segment_distance(px, py, pts: np.ndarray) -> np.ndarray:
    """Distance of points (px, py) to the polyline ``pts`` (k, 2)."""
    best = np.full(np.shape(px), np.inf)
    for a, b in zip(pts[:-1], pts[1:]):
        ab = b - a
        L2 = float(ab @ ab)
        if L2 <= 0:
            t = np.zeros_like(px)
        else:
            t = np.clip(((px - a[0]) * ab[0] + (py - a[1]) * ab[1]) / L2, 0.0, 1.0)
        dx = px - (a[0] + t * ab[0])
        dy = py - (a[1] + t * ab[1])
        best = np.minimum(best, np.hypot(dx, dy))
    return best


def rasterize(shapes: Sequence[StainShape], size: tuple[float, float], cell_size: float) -> np.ndarray:
    """Boolean (nx, ny) mask of cells whose centre lies inside any stain."""
    return rasterize_passes(shapes, size, cell_size) > 0


def rasterize_passes(shapes: Sequence[StainShape], size: tuple[float, float], cell_size: float) -> np.ndarray:
    """(nx, ny) int: wiping passes needed per cell (max over the stains covering it, 0 = clean)."""
    xs, ys = cell_centers(size, cell_size)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    need = np.zeros(X.shape, np.int32)
    for s in shapes:
        p = np.asarray(s.points, float)
        if s.kind == "blob":
            c, (ra, rb) = p[0], s.radii
            th = np.deg2rad(s.angle_deg)
            u = (X - c[0]) * np.cos(th) + (Y - c[1]) * np.sin(th)
            v = -(X - c[0]) * np.sin(th) + (Y - c[1]) * np.cos(th)
            inside = (u / ra) ** 2 + (v / rb) ** 2 <= 1.0
        else:
            inside = _segment_distance(X, Y, p) <= s.width / 2
        need[inside] = np.maximum(need[inside], int(s.passes))
    return need


def cell_centers(size: tuple[float, float], cell_size: float) -> tuple[np.ndarray, np.ndarray]:
    """Local x and y coordinates (m) of the cell centres of a grid covering the surface."""
    a, b = float(size[0]), float(size[1])
    nx, ny = max(1, int(np.floor(a / cell_size + 1e-9))), max(1, int(np.floor(b / cell_size + 1e-9)))
    xs = -a / 2 + (np.arange(nx) + 0.5) * (a / nx)
    ys = -b / 2 + (np.arange(ny) + 0.5) * (b / ny)
    return xs, ys


def contact_angles(tool_rotation: np.ndarray, normal: np.ndarray) -> tuple[float, float]:
    """Tilt of the tool axis from the inward normal, split about the tool x and y axes (rad).

    Returns ``(alpha, beta)``: ``alpha`` is the rotation about the tool x axis (the squeegee
    blade's long axis) and ``beta`` the rotation about the tool y axis, both measured from
    ``-normal`` to the tool z axis. A tool whose z axis equals ``-normal`` has (0, 0); a tool
    rotated by ``+a`` about its own x axis from that pose has ``alpha = +a``.
    """
    m = np.asarray(tool_rotation, float).T @ (-np.asarray(normal, float))  # -n in tool frame
    # tool rotated by +a about x: -n in tool frame = Rx(-a) e_z = (0, sin a, cos a)
    alpha = float(np.arctan2(m[1], m[2]))
    beta = float(np.arctan2(-m[0], m[2]))
    return alpha, beta


@dataclass
class ToolFootprint:
    """Rectangle of the tool on the surface, in the tool's (x, y) axes (m, half extents)."""

    half_x: float
    half_y: float


def tool_footprint(tool_spec: Any, cell_size: float = 0.005) -> ToolFootprint:
    """Footprint of a :class:`~scp_wbc.sim.tools.ToolSpec`: the sponge rectangle (``sponge.size``),
    or a thin band along the squeegee blade (``squeegee.blade_length`` x ``blade_width``, at least
    one cell wide)."""
    if getattr(tool_spec, "type", "sponge") == "squeegee":
        q = tool_spec.squeegee
        return ToolFootprint(float(q.blade_length) / 2, max(float(q.blade_width), cell_size) / 2)
    sx, sy = tool_spec.sponge.size
    return ToolFootprint(float(sx) / 2, float(sy) / 2)


@dataclass
class ContactCheck:
    """Why a tick did (not) count as a valid wiping contact."""

    valid: bool
    in_contact: bool
    force_ok: bool
    angle_ok: bool
    ends_ok: bool
    distance_ok: bool
    alpha: float = 0.0
    beta: float = 0.0


class StainField:
    """Boolean stain cells on the surface's local (x, y) grid, removed by valid wiping contact.

    ``dirty[i, j]`` is True while the cell centred at ``(xs[i], ys[j])`` is stained.
    ``initial`` is the layout's mask at reset. ``wipe_count[i, j]`` counts the distinct
    in-contact strokes whose footprint passed over the cell while it was still stained,
    including the stroke that removed it (see :meth:`begin_stroke`).
    ``need[i, j]`` is the number of valid passes still needed (a stain's ``passes``); one valid
    stroke lowers it by one (once per stroke; every valid update when no stroke is open).
    """

    def __init__(self, shapes: Sequence[StainShape], size: tuple[float, float], cell_size: float = 0.005,
                 distance_tol: float = 0.004):
        self.shapes = list(shapes)
        self.size = (float(size[0]), float(size[1]))
        self.cell_size = float(cell_size)
        self.distance_tol = float(distance_tol)
        self.xs, self.ys = cell_centers(self.size, self.cell_size)
        self.initial_need = rasterize_passes(self.shapes, self.size, self.cell_size)
        self.initial = self.initial_need > 0
        self.need = self.initial_need.copy()
        self.dirty = self.initial.copy()
        self.wipe_count = np.zeros(self.initial.shape, np.int32)
        self.removed_by = np.full(self.initial.shape, -1, np.int32)  # stroke id that removed the cell
        self._stroke = -1
        self._stroke_mask = np.zeros(self.initial.shape, bool)
        self._valid_mask = np.zeros(self.initial.shape, bool)
        self.version = 0  # increments whenever cells are removed (for redraws)

    @classmethod
    def from_spec(cls, spec: StainSpec, size: tuple[float, float], rng: np.random.Generator | int,
                  source: str = "") -> "StainField":
        """Generate a layout with :func:`generate_stains` and rasterise it."""
        return cls(generate_stains(spec, size, rng, source), size, spec.cell_size)

    # -------------------------------------------------------------- state
    @property
    def n_initial(self) -> int:
        return int(self.initial.sum())

    @property
    def n_remaining(self) -> int:
        return int(self.dirty.sum())

    @property
    def clean(self) -> bool:
        return not self.dirty.any()

    def reset(self) -> None:
        self.need = self.initial_need.copy()
        self._valid_mask[:] = False
        self.dirty = self.initial.copy()
        self.wipe_count[:] = 0
        self.removed_by[:] = -1
        self._stroke = -1
        self._stroke_mask[:] = False
        self.version += 1

    def dirty_points(self) -> np.ndarray:
        """(k, 2) local (x, y) of the remaining stained cell centres, m."""
        i, j = np.nonzero(self.dirty)
        return np.stack([self.xs[i], self.ys[j]], axis=1)

    def begin_stroke(self, stroke_id: int) -> None:
        """Start counting a new in-contact stroke (cells it covers get ``wipe_count += 1`` once)."""
        self._stroke = int(stroke_id)
        self._stroke_mask[:] = False
        self._valid_mask[:] = False

    def end_stroke(self) -> None:
        self._stroke = -1

    # -------------------------------------------------------------- footprint
    def footprint_mask(self, tool_pose: np.ndarray, surface: Any, footprint: ToolFootprint,
                       ) -> tuple[np.ndarray, tuple[slice, slice], float, np.ndarray]:
        """Cells under the tool footprint (a window of the grid).

        Returns ``(mask, (si, sj), signed_distance, normal)``: ``mask`` covers
        ``dirty[si, sj]``; the signed distance (m) of the tool point to the surface (+ = free
        side) and the surface normal (world) under the tool.
        """
        T = np.asarray(tool_pose, float)
        p = T[:3, 3]
        x, y, d = surface.project(p)
        x, y, d = float(np.asarray(x)), float(np.asarray(y)), float(np.asarray(d))
        F = np.asarray(surface.frame(x, y), float)  # world columns (t_x, t_y, n)
        n = F[:, 2]
        tx_local = F[:, :2].T @ T[:3, 0]  # tool x in the tangent basis
        nrm = np.linalg.norm(tx_local)
        ux = tx_local / nrm if nrm > 1e-9 else np.array([1.0, 0.0])
        uy = np.array([-ux[1], ux[0]])
        r = float(np.hypot(footprint.half_x, footprint.half_y)) + self.cell_size
        c = self.cell_size
        a, b = self.size
        i0 = max(0, int(np.floor((x - r + a / 2) / c)))
        i1 = min(len(self.xs), int(np.ceil((x + r + a / 2) / c)) + 1)
        j0 = max(0, int(np.floor((y - r + b / 2) / c)))
        j1 = min(len(self.ys), int(np.ceil((y + r + b / 2) / c)) + 1)
        si, sj = slice(i0, max(i0, i1)), slice(j0, max(j0, j1))
        X, Y = np.meshgrid(self.xs[si] - x, self.ys[sj] - y, indexing="ij")
        u = X * ux[0] + Y * ux[1]
        v = X * uy[0] + Y * uy[1]
        mask = (np.abs(u) <= footprint.half_x) & (np.abs(v) <= footprint.half_y)
        return mask, (si, sj), d, n

    def check_contact(self, contact: Any, tool_pose: np.ndarray, normal: np.ndarray, distance: float,
                      tool_spec: Any, contact_spec: Any) -> ContactCheck:
        """Validity of the current contact for removing stains (see :meth:`update`)."""
        in_contact = bool(getattr(contact, "in_contact", False))
        f = float(getattr(contact, "force_normal", 0.0))
        lo, hi = (float(v) for v in contact_spec.force_band)
        force_ok = lo <= f <= hi
        alpha, beta = contact_angles(np.asarray(tool_pose)[:3, :3], normal)
        tol = np.deg2rad(float(contact_spec.angle_tol_deg))
        nominal = np.deg2rad(float(getattr(contact_spec, "nominal_angle_deg", 0.0)))
        kind = getattr(tool_spec, "type", "sponge")
        if kind == "squeegee":
            angle_ok = abs(abs(alpha) - abs(nominal)) <= tol and abs(beta) <= tol
            ends = tuple(getattr(contact, "ends_touching", (False, False)))
            ends_ok = len(ends) == 2 and bool(ends[0]) and bool(ends[1])
        else:
            tilt = float(np.arccos(np.clip(-(np.asarray(tool_pose)[:3, 2] @ normal), -1.0, 1.0)))
            angle_ok = tilt <= tol
            ends_ok = True
        distance_ok = distance <= self.distance_tol
        valid = in_contact and force_ok and angle_ok and ends_ok and distance_ok
        return ContactCheck(valid, in_contact, force_ok, angle_ok, ends_ok, distance_ok, alpha, beta)

    def update(self, contact: Any, tool_pose: np.ndarray, surface: Any, tool_spec: Any,
               contact_spec: Any) -> int:
        """Remove stained cells under the tool if the contact is valid; return how many.

        Valid contact (all must hold):

        - ``contact.in_contact`` (the tool touches the surface) and the tool point is within
          ``distance_tol`` (m) of the true surface (penetration allowed);
        - the normal force ``contact.force_normal`` (N) lies in ``contact_spec.force_band``;
        - sponge: the tool z axis is within ``contact_spec.angle_tol_deg`` of ``-normal``;
        - squeegee: both blade ends touch (``contact.ends_touching``), the blade tilt about its
          long axis (tool x) is within ``angle_tol_deg`` of ``nominal_angle_deg`` in magnitude
          (the lean may point either way along the stroke) and the roll about tool y within
          ``angle_tol_deg`` of 0.

        Stained cells under the footprint (sponge rectangle / squeegee band) are also counted once
        per stroke in ``wipe_count`` whenever the tool is in contact during a stroke started with
        :meth:`begin_stroke`, valid or not (wipes that did not remove the cell count too).
        """
        if not bool(getattr(contact, "in_contact", False)):
            return 0
        fp = tool_footprint(tool_spec, self.cell_size)
        mask, (si, sj), d, n = self.footprint_mask(tool_pose, surface, fp)
        if not mask.any():
            return 0
        chk = self.check_contact(contact, tool_pose, n, d, tool_spec, contact_spec)
        if self._stroke >= 0 and chk.in_contact and chk.distance_ok:
            new = mask & ~self._stroke_mask[si, sj] & self.dirty[si, sj]
            self.wipe_count[si, sj] += new
            self._stroke_mask[si, sj] |= mask
        if not chk.valid:
            return 0
        hit = mask & self.dirty[si, sj]
        if self._stroke >= 0:
            hit &= ~self._valid_mask[si, sj]
            self._valid_mask[si, sj] |= hit
        if not hit.any():
            return 0
        need = self.need[si, sj]
        need[hit] -= 1
        gone = hit & (need <= 0)
        k = int(gone.sum())
        if k:
            self.dirty[si, sj] &= ~gone
            self.removed_by[si, sj][gone] = self._stroke
            self.version += 1
        return k

    # -------------------------------------------------------------- drawing helpers
    def texture(self, resolution: int | None = None, color=(0.10, 0.15, 0.75), background=(0.95, 0.95, 0.95),
                ) -> np.ndarray:
        """RGB uint8 image (ny, nx, 3) of the field: row 0 is local y = -b/2, column 0 x = -a/2."""
        img = np.empty((len(self.ys), len(self.xs), 3), np.uint8)
        img[:] = (np.asarray(background) * 255).astype(np.uint8)
        img[self.dirty.T] = (np.asarray(color) * 255).astype(np.uint8)
        return img

    def dirty_boxes(self) -> list[tuple[float, float, float, float]]:
        """Remaining stain as run-length boxes ``(x_center, y_center, half_x, half_y)`` (local, m).

        Consecutive dirty cells along x in a grid row are merged into one box, so a drawing
        needs far fewer primitives than cells.
        """
        out = []
        c = self.cell_size
        for j in range(self.dirty.shape[1]):
            col = self.dirty[:, j]
            if not col.any():
                continue
            d = np.diff(np.concatenate([[0], col.astype(np.int8), [0]]))
            starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]
            for s, e in zip(starts, ends):
                x0, x1 = self.xs[s] - c / 2, self.xs[e - 1] + c / 2
                out.append(((x0 + x1) / 2, float(self.ys[j]), (x1 - x0) / 2, c / 2))
        return out


# --------------------------------------------------------------------------------------------
# Safety
# --------------------------------------------------------------------------------------------


@dataclass
class UnsafeEvent:
    """One unsafe event: ``kind`` in {over_force, non_tool_contact, joint_limit}, time (s), detail."""

    kind: str
    time: float
    detail: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "time": float(self.time), "detail": self.detail}


class SafetyMonitor:
    """Detects unsafe events tick by tick; an event kind is reported once per onset.

    Args:
        over_force: normal force (N) above which contact is unsafe.
        q_min, q_max: joint limits (rad); a joint within ``limit_margin`` (rad) of a limit counts
            as "joint limit reached".
    """

    def __init__(self, over_force: float, q_min: np.ndarray, q_max: np.ndarray, limit_margin: float = 1e-3):
        self.over_force = float(over_force)
        self.q_min = np.asarray(q_min, float)
        self.q_max = np.asarray(q_max, float)
        self.limit_margin = float(limit_margin)
        self.events: list[UnsafeEvent] = []
        self._active: set[str] = set()

    def reset(self) -> None:
        self.events = []
        self._active = set()

    def check(self, time: float, contact: Any, q: np.ndarray) -> list[UnsafeEvent]:
        """Check one tick; returns the events whose onset is at this tick (also kept in ``events``)."""
        now: dict[str, str] = {}
        f = float(getattr(contact, "force_normal", 0.0))
        if f > self.over_force:
            now["over_force"] = f"normal force {f:.1f} N > {self.over_force:g} N"
        if bool(getattr(contact, "non_tool_contact", False)):
            now["non_tool_contact"] = "a robot link touches the surface"
        q = np.asarray(q, float)
        at = np.nonzero((q <= self.q_min + self.limit_margin) | (q >= self.q_max - self.limit_margin))[0]
        if at.size:
            now["joint_limit"] = f"joint(s) {at.tolist()} at limit"
        new = [UnsafeEvent(k, time, v) for k, v in now.items() if k not in self._active]
        self._active = set(now)
        self.events.extend(new)
        return new


# --------------------------------------------------------------------------------------------
# Strokes
# --------------------------------------------------------------------------------------------


class StrokeSegmenter:
    """Splits the tool motion into wiping strokes (passes), online, for any method.

    A stroke starts when the tool touches the surface and ends when contact has been lost for
    more than ``loss_time`` s or when the tangential motion reverses: once the tool has moved
    ``min_travel`` m from the stroke start, a later displacement of ``min_travel`` m whose
    direction makes more than 90 deg with the stroke's start-to-now direction starts a new
    stroke. ``stroke`` is the current stroke id (-1 when not in contact); ids increase from 0.
    """

    def __init__(self, min_travel: float = 0.01, loss_time: float = 0.05):
        self.min_travel = float(min_travel)
        self.loss_time = float(loss_time)
        self.reset()

    def reset(self) -> None:
        self.stroke, self.count = -1, 0
        self._start: np.ndarray | None = None
        self._anchor: np.ndarray | None = None
        self._lost_since: float | None = None

    def update(self, in_contact: bool, point: np.ndarray, t: float) -> tuple[int, bool]:
        """Feed the contact flag, the tool point (world, m) and the time (s); returns
        ``(stroke id, started a new stroke?)``. The id stays valid through short contact gaps."""
        p = np.asarray(point, float)
        if not in_contact:
            if self.stroke >= 0:
                if self._lost_since is None:
                    self._lost_since = float(t)
                elif t - self._lost_since > self.loss_time:
                    self.stroke, self._start, self._anchor, self._lost_since = -1, None, None, None
            return self.stroke, False
        self._lost_since = None
        if self.stroke < 0:
            return self._new(p), True
        if np.linalg.norm(p - self._anchor) >= self.min_travel:
            d_all = self._anchor - self._start
            step = p - self._anchor
            if np.linalg.norm(d_all) >= self.min_travel and float(d_all @ step) < 0.0:
                return self._new(p, start=self._anchor), True
            self._anchor = p
        return self.stroke, False

    def _new(self, p: np.ndarray, start: np.ndarray | None = None) -> int:
        self.stroke = self.count
        self.count += 1
        self._start = p.copy() if start is None else start.copy()
        self._anchor = p.copy()
        return self.stroke
