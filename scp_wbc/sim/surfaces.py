"""Ground-truth task surfaces: height fields in a local frame placed in the world by a pose.

Every surface is the set of local points ``(x, y, h(x, y))`` with ``x`` in ``[-a/2, a/2]`` and
``y`` in ``[-b/2, b/2]`` (``size = (a, b)`` in m), mapped to the world by ``pose`` (4x4,
world <- local). Local +z is the free side: normals point from the surface into free space.

Types: ``plane``, ``bumps`` (Gaussian bumps plus a saddle term), ``windscreen`` (doubly curved
panel with slight asymmetry) and ``mesh`` (a user's STL/OBJ file read as a height field in its
own frame: height and normal come from barycentric interpolation on the triangle under
``(x, y)``).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from scp_wbc.config import ConfigError, check_range, from_dict


class SurfaceError(ConfigError):
    """A surface specification or surface file is invalid."""


# --------------------------------------------------------------------------------------------
# Specs
# --------------------------------------------------------------------------------------------


@dataclass
class PoseSpec:
    """A rigid pose: translation ``xyz`` (m) and URDF-style roll/pitch/yaw ``rpy_deg`` (deg).

    The rotation is ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (fixed axes x, then y, then z).
    """

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def matrix(self) -> np.ndarray:
        """The pose as a 4x4 homogeneous matrix."""
        return pose_matrix(self.xyz, self.rpy_deg)


def pose_matrix(xyz, rpy_deg) -> np.ndarray:
    """4x4 matrix from translation (m) and roll/pitch/yaw in degrees (fixed-axis x-y-z)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", np.asarray(rpy_deg, float), degrees=True).as_matrix()
    T[:3, 3] = np.asarray(xyz, float)
    return T


@dataclass
class Bump:
    """One Gaussian bump ``height * exp(-((x-cx)^2/(2 sx^2) + (y-cy)^2/(2 sy^2)))`` (m)."""

    center: tuple[float, float]
    height: float
    sigma: tuple[float, float] = (0.1, 0.1)

    def validate(self, source: str) -> None:
        for i, s in enumerate(self.sigma):
            check_range(source, f"surface.params.bumps.sigma[{i}]", s, 1e-3, 10.0)
        check_range(source, "surface.params.bumps.height", self.height, -0.5, 0.5)


def _default_bumps() -> list[Bump]:
    return [
        Bump(center=(-0.12, -0.08), height=0.045, sigma=(0.09, 0.07)),
        Bump(center=(0.13, 0.09), height=0.035, sigma=(0.08, 0.10)),
        Bump(center=(0.10, -0.13), height=-0.025, sigma=(0.07, 0.07)),
    ]


@dataclass
class PlaneParams:
    """A flat plane has no parameters."""


@dataclass
class BumpsParams:
    """Free-form surface: sum of Gaussian bumps plus ``saddle * (x^2 - y^2)`` (saddle in 1/m)."""

    bumps: list[Bump] = field(default_factory=_default_bumps)
    saddle: float = 0.15

    def validate(self, source: str) -> None:
        check_range(source, "surface.params.saddle", self.saddle, -5.0, 5.0)


@dataclass
class WindscreenParams:
    """Doubly curved panel ``h = -(x^2/(2 R_x) + y^2/(2 R_y)) + asymmetry * x^3 + twist * x * y``.

    ``radius_x``, ``radius_y``: radii of curvature at the centre (m); ``asymmetry`` in 1/m^2;
    ``twist`` in 1/m.
    """

    radius_x: float = 0.9
    radius_y: float = 0.7
    asymmetry: float = 0.08
    twist: float = 0.04

    def validate(self, source: str) -> None:
        check_range(source, "surface.params.radius_x", self.radius_x, 0.1, 100.0)
        check_range(source, "surface.params.radius_y", self.radius_y, 0.1, 100.0)
        check_range(source, "surface.params.asymmetry", self.asymmetry, -5.0, 5.0)
        check_range(source, "surface.params.twist", self.twist, -5.0, 5.0)


@dataclass
class MeshParams:
    """A triangle mesh read from ``path`` (STL or OBJ). ``scale`` multiplies the file's
    coordinates (e.g. 0.001 for a CAD file in mm). The mesh is shifted in x and y so that its
    footprint's bounding box is centred on the local origin; its z values are kept."""

    scale: float = 1.0

    def validate(self, source: str) -> None:
        check_range(source, "surface.params.scale", self.scale, 1e-6, 1e6)


PARAMS_TYPES: dict[str, type] = {
    "plane": PlaneParams,
    "bumps": BumpsParams,
    "windscreen": WindscreenParams,
    "mesh": MeshParams,
}


@dataclass
class SurfaceSpec:
    """Surface section of a task file.

    ``type``: plane | bumps | windscreen | mesh; ``size``: (a, b) extent of the local x/y
    rectangle in m (for ``mesh`` it may be omitted: the footprint's bounding box is used);
    ``pose``: world <- local; ``params``: per-type parameters (see ``*Params``); ``path``:
    mesh file (``mesh`` only; relative paths resolve against the task file's folder).
    """

    type: Literal["plane", "bumps", "windscreen", "mesh"]
    size: tuple[float, float] | None = None
    pose: PoseSpec = field(default_factory=PoseSpec)
    params: dict[str, Any] = field(default_factory=dict)
    path: str | None = None
    # not dataclass fields (so that to_dict round-trips): typed params and the file's folder
    parsed = None
    base_dir = None  # Path | None

    def validate(self, source: str) -> None:
        self.parsed = from_dict(PARAMS_TYPES[self.type], dict(self.params), source, prefix="surface.params")
        if self.size is None and self.type != "mesh":
            raise SurfaceError(f"{source}: key 'surface.size': required for type '{self.type}' "
                               "(expected [a, b] in m)")
        if self.size is not None:
            for i, s in enumerate(self.size):
                check_range(source, f"surface.size[{i}]", s, 0.01, 10.0)
        if self.type == "mesh" and not self.path:
            raise SurfaceError(f"{source}: key 'surface.path': required for type 'mesh' "
                               "(expected a path to an STL or OBJ file)")
        if self.type != "mesh" and self.path:
            raise SurfaceError(f"{source}: key 'surface.path': only allowed for type 'mesh'")

    def params_obj(self, source: str = "") -> Any:
        """Typed parameters (parsed on validation)."""
        if self.parsed is None:
            self.validate(source)
        return self.parsed


# --------------------------------------------------------------------------------------------
# Surfaces
# --------------------------------------------------------------------------------------------


class Surface:
    """Height-field surface in a local frame placed by ``pose`` (world <- local).

    Subclasses implement :meth:`height` and :meth:`height_grad` in local coordinates (m).
    """

    kind = "surface"

    def __init__(self, size: tuple[float, float], pose: np.ndarray | None = None):
        self.size = (float(size[0]), float(size[1]))
        self.pose = np.eye(4) if pose is None else np.asarray(pose, float).copy()

    # ---- local height field -----------------------------------------------------------------
    def height(self, x, y) -> np.ndarray:
        """Local z (m) of the surface at local (x, y)."""
        raise NotImplementedError

    def height_grad(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """(dh/dx, dh/dy) at local (x, y)."""
        raise NotImplementedError

    def local_normal(self, x, y) -> np.ndarray:
        """Unit normal in the local frame, free side (+z component > 0), shape (..., 3)."""
        gx, gy = self.height_grad(x, y)
        n = np.stack(np.broadcast_arrays(-gx, -gy, np.ones_like(gx)), axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    # ---- world quantities -------------------------------------------------------------------
    @property
    def rotation(self) -> np.ndarray:
        return self.pose[:3, :3]

    def to_world(self, p_local) -> np.ndarray:
        """Local points (..., 3) -> world points (..., 3)."""
        p = np.asarray(p_local, float)
        return p @ self.pose[:3, :3].T + self.pose[:3, 3]

    def to_local(self, p_world) -> np.ndarray:
        """World points (..., 3) -> local points (..., 3)."""
        p = np.asarray(p_world, float)
        return (p - self.pose[:3, 3]) @ self.pose[:3, :3]

    def point(self, x, y) -> np.ndarray:
        """World point (..., 3) of the surface at local (x, y)."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        return self.to_world(np.stack([x, y, self.height(x, y)], axis=-1))

    def normal(self, x, y) -> np.ndarray:
        """World unit normal (..., 3) on the free side."""
        return self.local_normal(x, y) @ self.pose[:3, :3].T

    def frame(self, x, y) -> np.ndarray:
        """World rotation (..., 3, 3) with columns (t_x, t_y, n); t_x is the local x axis
        projected on the tangent plane."""
        n = self.normal(x, y)
        ex = np.broadcast_to(self.pose[:3, 0], n.shape)
        tx = ex - np.sum(ex * n, axis=-1, keepdims=True) * n
        tx = tx / np.linalg.norm(tx, axis=-1, keepdims=True)
        ty = np.cross(n, tx)
        return np.stack([tx, ty, n], axis=-1)

    def project(self, p_world, iterations: int = 60) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest surface point to world points ``p_world`` (..., 3).

        Returns local ``(x, y, signed_distance)``; the distance is along the normal, positive on
        the free side. Solved by Gauss-Newton on ``|S(x, y) - p|^2`` from the vertical foot point.
        """
        pl = self.to_local(p_world)
        px, py, pz = pl[..., 0], pl[..., 1], pl[..., 2]
        x, y = px.copy(), py.copy()
        for _ in range(iterations):
            h = self.height(x, y)
            gx, gy = self.height_grad(x, y)
            # residual r = S - p, Jacobian columns Sx = (1, 0, gx), Sy = (0, 1, gy)
            rx, ry, rz = x - px, y - py, h - pz
            a11 = 1.0 + gx * gx
            a12 = gx * gy
            a22 = 1.0 + gy * gy
            b1 = rx + gx * rz
            b2 = ry + gy * rz
            det = a11 * a22 - a12 * a12
            dx = (a22 * b1 - a12 * b2) / det
            dy = (a11 * b2 - a12 * b1) / det
            x = x - dx
            y = y - dy
            if np.all(np.abs(dx) + np.abs(dy) < 1e-12):
                break
        n = self.local_normal(x, y)
        d = (px - x) * n[..., 0] + (py - y) * n[..., 1] + (pz - self.height(x, y)) * n[..., 2]
        return x, y, d

    def contains(self, x, y, margin: float = 0.0) -> np.ndarray:
        """True where local (x, y) lies inside the rectangle shrunk by ``margin`` (m)."""
        a, b = self.size
        return (np.abs(np.asarray(x)) <= a / 2 - margin) & (np.abs(np.asarray(y)) <= b / 2 - margin)

    def grid(self, resolution: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
        """Local 1-D sample coordinates (xs, ys) covering the rectangle at ``resolution`` (m)."""
        a, b = self.size
        nx = max(2, int(np.ceil(a / resolution)) + 1)
        ny = max(2, int(np.ceil(b / resolution)) + 1)
        return np.linspace(-a / 2, a / 2, nx), np.linspace(-b / 2, b / 2, ny)

    def mesh(self, resolution: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
        """Triangulated surface: world vertices (V, 3) and faces (F, 3) int, counter-clockwise
        seen from the free side (face normals point to the free side)."""
        xs, ys = self.grid(resolution)
        X, Y = np.meshgrid(xs, ys, indexing="xy")  # (ny, nx)
        verts = self.point(X.ravel(), Y.ravel())
        nx = len(xs)
        j, i = np.meshgrid(np.arange(len(ys) - 1), np.arange(nx - 1), indexing="ij")
        v00 = (j * nx + i).ravel()
        v10 = v00 + 1
        v01 = v00 + nx
        v11 = v01 + 1
        faces = np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)])
        return verts, faces.astype(np.int64)

    def sample(self, n: int, rng: np.random.Generator, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """``n`` world points and normals, uniform in local (x, y) inside the shrunk rectangle."""
        a, b = self.size
        x = rng.uniform(-a / 2 + margin, a / 2 - margin, n)
        y = rng.uniform(-b / 2 + margin, b / 2 - margin, n)
        return self.point(x, y), self.normal(x, y)

    def height_range(self, resolution: float = 0.01) -> tuple[float, float]:
        """(min, max) local height over the rectangle."""
        xs, ys = self.grid(resolution)
        X, Y = np.meshgrid(xs, ys)
        h = self.height(X, Y)
        return float(h.min()), float(h.max())


class PlaneSurface(Surface):
    """The plane local z = 0."""

    kind = "plane"

    def height(self, x, y):
        return np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape)

    def height_grad(self, x, y):
        z = self.height(x, y)
        return z, z.copy()

    def project(self, p_world, iterations: int = 0):
        pl = self.to_local(p_world)
        return pl[..., 0], pl[..., 1], pl[..., 2]


class BumpsSurface(Surface):
    """Gaussian bumps plus a saddle term (see :class:`BumpsParams`)."""

    kind = "bumps"

    def __init__(self, size, pose=None, params: BumpsParams | None = None):
        super().__init__(size, pose)
        self.params = params or BumpsParams()
        self._c = np.array([b.center for b in self.params.bumps], float).reshape(-1, 2)
        self._a = np.array([b.height for b in self.params.bumps], float)
        self._s = np.array([b.sigma for b in self.params.bumps], float).reshape(-1, 2)

    def _terms(self, x, y):
        x = np.asarray(x, float)[..., None]
        y = np.asarray(y, float)[..., None]
        dx = x - self._c[:, 0]
        dy = y - self._c[:, 1]
        g = self._a * np.exp(-0.5 * (dx**2 / self._s[:, 0] ** 2 + dy**2 / self._s[:, 1] ** 2))
        return dx, dy, g

    def height(self, x, y):
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        _, _, g = self._terms(x, y)
        return g.sum(-1) + self.params.saddle * (x**2 - y**2)

    def height_grad(self, x, y):
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        dx, dy, g = self._terms(x, y)
        gx = -(g * dx / self._s[:, 0] ** 2).sum(-1) + 2 * self.params.saddle * x
        gy = -(g * dy / self._s[:, 1] ** 2).sum(-1) - 2 * self.params.saddle * y
        return gx, gy


class WindscreenSurface(Surface):
    """Doubly curved panel (see :class:`WindscreenParams`), convex towards the free side."""

    kind = "windscreen"

    def __init__(self, size, pose=None, params: WindscreenParams | None = None):
        super().__init__(size, pose)
        self.params = params or WindscreenParams()

    def height(self, x, y):
        p = self.params
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        return -(x**2 / (2 * p.radius_x) + y**2 / (2 * p.radius_y)) + p.asymmetry * x**3 + p.twist * x * y

    def height_grad(self, x, y):
        p = self.params
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        gx = -x / p.radius_x + 3 * p.asymmetry * x**2 + p.twist * y
        gy = -y / p.radius_y + p.twist * x
        return gx, gy


# --------------------------------------------------------------------------------------------
# Mesh files
# --------------------------------------------------------------------------------------------


def read_mesh_file(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read an STL (binary or ASCII) or OBJ file: vertices (V, 3) float, faces (F, 3) int.

    Raises:
        SurfaceError: missing file, unknown extension or no triangles.
    """
    path = Path(path)
    if not path.is_file():
        raise SurfaceError(f"surface mesh file not found: {path}")
    ext = path.suffix.lower()
    if ext == ".stl":
        verts, faces = _read_stl(path)
    elif ext == ".obj":
        verts, faces = _read_obj(path)
    else:
        raise SurfaceError(f"surface mesh file {path}: unsupported extension '{ext}' (expected .stl or .obj)")
    if len(faces) == 0:
        raise SurfaceError(f"surface mesh file {path}: no triangles")
    return verts, faces


def _read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    raw = path.read_bytes()
    if len(raw) >= 84:
        (n,) = struct.unpack("<I", raw[80:84])
        if 84 + 50 * n == len(raw):
            rec = np.frombuffer(raw, dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]),
                                count=n, offset=84)
            tri = rec["v"].astype(float).reshape(-1, 3)
            return _weld(tri)
    text = raw.decode("ascii", errors="replace")
    pts = [list(map(float, line.split()[1:4])) for line in text.splitlines()
           if line.strip().startswith("vertex")]
    if len(pts) % 3 or not pts:
        raise SurfaceError(f"surface mesh file {path}: not a valid STL")
    return _weld(np.array(pts, float))


def _weld(tri_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge coincident corners of a triangle soup (3F, 3) into an indexed mesh."""
    key = np.round(tri_points, 9)
    verts, inv = np.unique(key, axis=0, return_inverse=True)
    return verts, inv.reshape(-1, 3).astype(np.int64)


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    verts, faces = [], []
    for line in path.read_text(errors="replace").splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            verts.append([float(v) for v in parts[1:4]])
        elif parts[0] == "f":
            idx = [int(p.split("/")[0]) for p in parts[1:]]
            idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
            for k in range(1, len(idx) - 1):  # fan triangulation of polygons
                faces.append([idx[0], idx[k], idx[k + 1]])
    return np.array(verts, float).reshape(-1, 3), np.array(faces, np.int64).reshape(-1, 3)


def write_obj(path: str | Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Write an indexed triangle mesh as OBJ."""
    lines = [f"v {v[0]:.9g} {v[1]:.9g} {v[2]:.9g}" for v in vertices]
    lines += [f"f {f[0] + 1} {f[1] + 1} {f[2] + 1}" for f in faces]
    Path(path).write_text("\n".join(lines) + "\n")


class MeshSurface(Surface):
    """A triangle mesh read as a height field in its local frame.

    For local (x, y) the triangle whose footprint contains (x, y) and lies highest is used;
    the height is interpolated barycentrically and so is the (area-weighted) vertex normal,
    which gives a smooth normal; :meth:`height_grad` is the gradient implied by that normal.
    Outside the footprint the nearest vertex's height and normal are used.
    """

    kind = "mesh"

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, size=None, pose=None, source: str = ""):
        v = np.asarray(vertices, float).copy()
        f = np.asarray(faces, np.int64)
        lo, hi = v[:, :2].min(0), v[:, :2].max(0)
        v[:, :2] -= (lo + hi) / 2
        ext = hi - lo
        if size is None:
            size = (float(ext[0]), float(ext[1]))
        if min(size) <= 0:
            raise SurfaceError(f"{source}: mesh has an empty footprint")
        super().__init__(size, pose)
        # orient faces so that their normals point to +z (free side); drop vertical faces
        p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        cross = np.cross(p1 - p0, p2 - p0)
        keep = np.abs(cross[:, 2]) > 1e-14
        f = f[keep]
        cross = cross[keep]
        flip = cross[:, 2] < 0
        f[flip] = f[flip][:, [0, 2, 1]]
        cross[flip] *= -1
        if len(f) == 0:
            raise SurfaceError(f"{source}: mesh has no face that can be read as a height field")
        self.vertices, self.faces = v, f
        vn = np.zeros_like(v)
        for k in range(3):
            np.add.at(vn, f[:, k], cross)
        vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
        self.vertex_normals = vn
        self._build_grid()
        self._kdtree = cKDTree(v[:, :2])

    def _build_grid(self) -> None:
        v, f = self.vertices, self.faces
        tri = v[f][:, :, :2]  # (F, 3, 2)
        tmin, tmax = tri.min(1), tri.max(1)
        self._lo = v[:, :2].min(0) - 1e-9
        span = v[:, :2].max(0) + 1e-9 - self._lo
        n_cells = int(np.clip(np.sqrt(len(f)) , 1, 256))
        self._ncell = np.maximum(1, np.round(n_cells * span / span.max())).astype(int)
        self._cell = span / self._ncell
        i0 = np.floor((tmin - self._lo) / self._cell).astype(int)
        i1 = np.floor((tmax - self._lo) / self._cell).astype(int)
        i0 = np.clip(i0, 0, self._ncell - 1)
        i1 = np.clip(i1, 0, self._ncell - 1)
        buckets: list[list[int]] = [[] for _ in range(int(self._ncell.prod()))]
        for t in range(len(f)):
            for cx in range(i0[t, 0], i1[t, 0] + 1):
                for cy in range(i0[t, 1], i1[t, 1] + 1):
                    buckets[cx * self._ncell[1] + cy].append(t)
        width = max(1, max(len(b) for b in buckets))
        table = np.full((len(buckets), width), -1, np.int64)
        for c, b in enumerate(buckets):
            table[c, : len(b)] = b
        self._table = table

    def _locate(self, x, y):
        """Triangle index (-1 if none) and barycentric weights (..., 3) for local (x, y)."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        shape = x.shape
        q = np.stack([x.ravel(), y.ravel()], -1)
        c = np.floor((q - self._lo) / self._cell).astype(int)
        inside = np.all((c >= 0) & (c < self._ncell), axis=1)
        c = np.clip(c, 0, self._ncell - 1)
        cand = self._table[c[:, 0] * self._ncell[1] + c[:, 1]]  # (N, K)
        valid = cand >= 0
        tri = self.vertices[self.faces[np.where(valid, cand, 0)]]  # (N, K, 3, 3)
        a, b, cc = tri[..., 0, :2], tri[..., 1, :2], tri[..., 2, :2]
        qq = q[:, None, :]
        v0, v1, v2 = b - a, cc - a, qq - a
        d00 = np.sum(v0 * v0, -1)
        d01 = np.sum(v0 * v1, -1)
        d11 = np.sum(v1 * v1, -1)
        d20 = np.sum(v2 * v0, -1)
        d21 = np.sum(v2 * v1, -1)
        den = d00 * d11 - d01 * d01
        den = np.where(np.abs(den) < 1e-300, 1e-300, den)
        w1 = (d11 * d20 - d01 * d21) / den
        w2 = (d00 * d21 - d01 * d20) / den
        w0 = 1.0 - w1 - w2
        eps = -1e-9
        hit = valid & (w0 >= eps) & (w1 >= eps) & (w2 >= eps) & inside[:, None]
        z = w0 * tri[..., 0, 2] + w1 * tri[..., 1, 2] + w2 * tri[..., 2, 2]
        z = np.where(hit, z, -np.inf)
        k = np.argmax(z, axis=1)
        rows = np.arange(len(q))
        found = hit[rows, k]
        tidx = np.where(found, cand[rows, k], -1)
        w = np.stack([w0[rows, k], w1[rows, k], w2[rows, k]], -1)
        return tidx.reshape(shape), w.reshape(*shape, 3), q

    def _eval(self, x, y):
        tidx, w, q = self._locate(x, y)
        shape = tidx.shape
        t = tidx.ravel()
        w = w.reshape(-1, 3)
        safe = np.where(t >= 0, t, 0)
        fv = self.faces[safe]  # (N, 3)
        h = np.sum(w * self.vertices[fv][:, :, 2], -1)
        n = np.sum(w[:, :, None] * self.vertex_normals[fv], 1)
        miss = t < 0
        if np.any(miss):
            _, nearest = self._kdtree.query(q[miss])
            h[miss] = self.vertices[nearest, 2]
            n[miss] = self.vertex_normals[nearest]
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        return h.reshape(shape), n.reshape(*shape, 3)

    def height(self, x, y):
        return self._eval(x, y)[0]

    def local_normal(self, x, y):
        return self._eval(x, y)[1]

    def height_grad(self, x, y):
        n = self._eval(x, y)[1]
        nz = np.maximum(n[..., 2], 1e-6)
        return -n[..., 0] / nz, -n[..., 1] / nz


# --------------------------------------------------------------------------------------------
# Factory
# --------------------------------------------------------------------------------------------


def make_surface(spec: SurfaceSpec, source: str = "") -> Surface:
    """Build the :class:`Surface` described by ``spec`` (a validated :class:`SurfaceSpec`).

    Raises:
        SurfaceError: bad parameters or, for ``mesh``, a missing/unreadable file.
    """
    params = spec.params_obj(source)
    pose = spec.pose.matrix()
    if spec.type == "plane":
        return PlaneSurface(spec.size, pose)
    if spec.type == "bumps":
        return BumpsSurface(spec.size, pose, params)
    if spec.type == "windscreen":
        return WindscreenSurface(spec.size, pose, params)
    path = Path(spec.path)
    if not path.is_absolute() and spec.base_dir is not None:
        path = spec.base_dir / path
    if not path.is_file():
        where = f"{source}: " if source else ""
        raise SurfaceError(f"{where}key 'surface.path': mesh file not found: {path}")
    verts, faces = read_mesh_file(path)
    return MeshSurface(verts * params.scale, faces, spec.size, pose, source=source or str(path))


def surface_from_dict(data: dict[str, Any], source: str = "", base_dir: str | Path | None = None) -> Surface:
    """Convenience: parse a surface mapping (as in a task file) and build it."""
    spec = from_dict(SurfaceSpec, data, source, prefix="surface")
    spec.base_dir = None if base_dir is None else Path(base_dir)
    return make_surface(spec, source)


__all__ = [
    "Bump", "BumpsParams", "BumpsSurface", "MeshParams", "MeshSurface", "PlaneParams", "PlaneSurface",
    "PoseSpec", "Surface", "SurfaceError", "SurfaceSpec", "WindscreenParams", "WindscreenSurface",
    "make_surface", "pose_matrix", "read_mesh_file", "surface_from_dict", "write_obj",
]
