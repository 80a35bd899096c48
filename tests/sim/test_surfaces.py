"""Task surfaces: meshes, normals, projections and frames agree with the analytic height fields."""

from __future__ import annotations

import numpy as np
import pytest

from scp_wbc.config import ConfigError, from_dict
from scp_wbc.sim.surfaces import (
    MeshSurface,
    SurfaceError,
    SurfaceSpec,
    make_surface,
    read_mesh_file,
    surface_from_dict,
    write_obj,
)

POSE = {"xyz": [0.55, -0.05, 0.3], "rpy_deg": [10.0, -40.0, 15.0]}
SPECS = {
    "plane": {"type": "plane", "size": [0.4, 0.5], "pose": POSE},
    "bumps": {"type": "bumps", "size": [0.4, 0.45], "pose": POSE},
    "windscreen": {"type": "windscreen", "size": [0.4, 0.5], "pose": POSE,
                   "params": {"radius_x": 0.9, "radius_y": 0.7, "asymmetry": 0.1, "twist": 0.05}},
}


@pytest.fixture(params=list(SPECS))
def surface(request):
    return surface_from_dict(SPECS[request.param], "test.yaml")


def test_mesh_vertices_lie_on_surface_and_faces_face_the_free_side(surface):
    V, F = surface.mesh(0.01)
    a, b = surface.size
    assert len(V) == 41 * 51 or len(V) == 41 * 46
    local = surface.to_local(V)
    assert np.all(np.abs(local[:, 0]) <= a / 2 + 1e-12) and np.all(np.abs(local[:, 1]) <= b / 2 + 1e-12)
    np.testing.assert_allclose(local[:, 2], surface.height(local[:, 0], local[:, 1]), atol=1e-12)
    # face normals (from the triangles) agree with the analytic normals at the face centroids
    tri = V[F]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    c = surface.to_local(tri.mean(1))
    n = surface.normal(c[:, 0], c[:, 1])
    ang = np.degrees(np.arccos(np.clip(np.sum(fn * n, 1), -1, 1)))
    assert ang.max() < 2.0


def test_normals_match_finite_differences_and_are_unit(surface):
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-0.18, 0.18, 50), rng.uniform(-0.2, 0.2, 50)
    e = 1e-6
    px = (surface.point(x + e, y) - surface.point(x - e, y)) / (2 * e)
    py = (surface.point(x, y + e) - surface.point(x, y - e)) / (2 * e)
    n_fd = np.cross(px, py)
    n_fd /= np.linalg.norm(n_fd, axis=1, keepdims=True)
    n = surface.normal(x, y)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(n, n_fd, atol=1e-7)
    gx, gy = surface.height_grad(x, y)
    np.testing.assert_allclose(gx, (surface.height(x + e, y) - surface.height(x - e, y)) / (2 * e), atol=1e-7)
    np.testing.assert_allclose(gy, (surface.height(x, y + e) - surface.height(x, y - e)) / (2 * e), atol=1e-7)
    # normals point to the free side: the local +z side
    assert np.all(surface.local_normal(x, y)[:, 2] > 0)


def test_frame_is_orthonormal_with_normal_third(surface):
    R = surface.frame(np.array([0.0, 0.1]), np.array([0.0, -0.1]))
    for Ri in R:
        np.testing.assert_allclose(Ri.T @ Ri, np.eye(3), atol=1e-12)
        assert np.linalg.det(Ri) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, :, 2], surface.normal(np.array([0.0, 0.1]), np.array([0.0, -0.1])))


def test_project_recovers_offset_points(surface):
    rng = np.random.default_rng(2)
    p, n = surface.sample(200, rng, margin=0.05)
    d = rng.uniform(-0.01, 0.05, 200)
    x, y, dist = surface.project(p + d[:, None] * n)
    np.testing.assert_allclose(dist, d, atol=1e-9)
    np.testing.assert_allclose(surface.point(x, y), p, atol=1e-9)
    assert surface.contains(x, y).all()


def test_free_form_and_windscreen_relief():
    bumps = surface_from_dict(SPECS["bumps"])
    lo, hi = bumps.height_range()
    assert 0.03 < hi - lo < 0.15  # several cm of relief over ~0.45 m
    ws = surface_from_dict(SPECS["windscreen"])
    # doubly curved: curvature of the same sign in both directions at the centre
    e = 1e-3
    hxx = (ws.height(e, 0) - 2 * ws.height(0, 0) + ws.height(-e, 0)) / e**2
    hyy = (ws.height(0, e) - 2 * ws.height(0, 0) + ws.height(0, -e)) / e**2
    assert hxx < 0 and hyy < 0
    assert 1 / 1.3 < -hxx < 1 / 0.5 and 1 / 1.3 < -hyy < 1 / 0.5


@pytest.mark.parametrize("kind", ["bumps", "windscreen"])
@pytest.mark.parametrize("ext", ["obj", "stl"])
def test_mesh_surface_matches_the_analytic_surface(tmp_path, kind, ext):
    ref = surface_from_dict({**SPECS[kind], "pose": {}})
    V, F = ref.mesh(0.005)
    path = tmp_path / f"s.{ext}"
    if ext == "obj":
        write_obj(path, V, F)
    else:
        _write_ascii_stl(path, V, F)
    ms = surface_from_dict({"type": "mesh", "path": str(path), "pose": POSE})
    ref.pose = ms.pose
    assert isinstance(ms, MeshSurface)
    assert ms.size == pytest.approx(ref.size)
    rng = np.random.default_rng(3)
    x, y = rng.uniform(-0.19, 0.19, 500), rng.uniform(-0.2, 0.2, 500)
    np.testing.assert_allclose(ms.height(x, y), ref.height(x, y), atol=2e-4)
    ang = np.degrees(np.arccos(np.clip(np.sum(ms.normal(x, y) * ref.normal(x, y), -1), -1, 1)))
    assert ang.max() < 1.0
    np.testing.assert_allclose(ms.point(x, y), ref.point(x, y), atol=2e-4)


def _write_ascii_stl(path, V, F):
    lines = ["solid s"]
    for f in F:
        lines.append(" facet normal 0 0 1\n  outer loop")
        lines += [f"   vertex {V[i][0]:.9g} {V[i][1]:.9g} {V[i][2]:.9g}" for i in f]
        lines.append("  endloop\n endfacet")
    lines.append("endsolid s")
    path.write_text("\n".join(lines))


def test_stl_reader_welds_vertices(tmp_path):
    ref = surface_from_dict({**SPECS["plane"], "pose": {}})
    V, F = ref.mesh(0.1)
    _write_ascii_stl(tmp_path / "p.stl", V, F)
    V2, F2 = read_mesh_file(tmp_path / "p.stl")
    assert len(V2) == len(V) and len(F2) == len(F)


def test_missing_mesh_file_is_a_clear_error(tmp_path):
    missing = tmp_path / "nope.stl"
    with pytest.raises(SurfaceError, match="nope.stl"):
        surface_from_dict({"type": "mesh", "path": str(missing)}, "task.yaml")
    with pytest.raises(SurfaceError, match="unsupported extension"):
        (tmp_path / "x.ply").write_text("ply")
        read_mesh_file(tmp_path / "x.ply")


def test_bad_surface_specs_name_the_key():
    with pytest.raises(ConfigError, match=r"task.yaml.*surface.params.radius_z"):
        from_dict(SurfaceSpec, {"type": "windscreen", "size": [0.4, 0.4], "params": {"radius_z": 1.0}},
                  "task.yaml", prefix="surface")
    with pytest.raises(ConfigError, match=r"surface.size\[0\].*out of range"):
        from_dict(SurfaceSpec, {"type": "plane", "size": [-0.4, 0.4]}, "task.yaml", prefix="surface")
    with pytest.raises(ConfigError, match=r"surface.type"):
        from_dict(SurfaceSpec, {"type": "sphere", "size": [0.4, 0.4]}, "task.yaml", prefix="surface")
    with pytest.raises(ConfigError, match=r"surface.path"):
        from_dict(SurfaceSpec, {"type": "mesh"}, "task.yaml", prefix="surface")


def test_make_surface_uses_the_pose():
    spec = from_dict(SurfaceSpec, SPECS["plane"], "t", prefix="surface")
    s = make_surface(spec)
    np.testing.assert_allclose(s.point(0.0, 0.0), POSE["xyz"])
    np.testing.assert_allclose(s.normal(0.0, 0.0), s.pose[:3, 2])
