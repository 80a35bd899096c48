"""SurfaceModel: accuracy against ground-truth surfaces, derivatives, projection, prior, I/O."""

from __future__ import annotations

import numpy as np
import pytest

from scp_wbc import quaternion as Q
from scp_wbc.config import ConfigError
from scp_wbc.surface import OutsideDomainError, SurfaceConfig, SurfaceFitError, SurfaceModel

from .conftest import demo_data, make_truth, tool_quats

KINDS = ["plane", "bumps", "windscreen", "mesh"]


@pytest.mark.parametrize("kind", KINDS)
def test_fit_accuracy_on_held_out_points(kind, fitted):
    truth, model = fitted(kind)
    rng = np.random.default_rng(11)
    a, b = truth.size
    x = rng.uniform(-a / 2 + 0.03, a / 2 - 0.03, 1000)
    y = rng.uniform(-b / 2 + 0.03, b / 2 - 0.03, 1000)
    proj = model.project(truth.point(x, y))
    assert np.all(proj.in_domain)
    xt, yt, d = truth.project(proj.point)
    rms_mm = 1e3 * np.sqrt(np.mean(d**2))
    ang = np.degrees(np.arccos(np.clip(np.sum(truth.normal(xt, yt) * proj.normal, -1), -1, 1)))
    print(f"{kind}: rms {rms_mm:.3f} mm, normal rms {np.sqrt(np.mean(ang**2)):.3f} deg, "
          f"p95 {np.percentile(ang, 95):.3f}")
    assert rms_mm < 0.5
    assert np.sqrt(np.mean(ang**2)) < 1.0
    assert np.percentile(ang, 95) < 1.0


def test_frame_orientation_follows_tool_axes(fitted):
    truth, model = fitted("bumps")
    assert np.dot(model.frame.axes[:, 2], truth.pose[:3, 2]) > 0.9
    assert np.allclose(model.frame.axes.T @ model.frame.axes, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(model.frame.axes), 1.0)
    # demonstrated region maps to [-1, 1]^2
    uv = model.to_uv(model.demo_points)
    assert np.allclose(uv.min(0), -1.0) and np.allclose(uv.max(0), 1.0)


def test_analytic_gradient_and_normal(fitted):
    _, model = fitted("bumps")
    rng = np.random.default_rng(3)
    uv = rng.uniform(-0.9, 0.9, size=(50, 2))
    P, J = model.point_jacobian(uv)
    eps = 1e-6
    for c in range(2):
        du = np.zeros(2)
        du[c] = eps
        fd = (model.point(uv + du) - model.point(uv - du)) / (2 * eps)
        assert np.allclose(J[..., c], fd, atol=1e-7)
    n = model.normal(uv)
    assert np.allclose(np.einsum("kc,kca->ka", n, J), 0.0, atol=1e-12)
    F = model.tangent_frame(uv)
    assert np.allclose(np.einsum("kba,kbc->kac", F, F), np.eye(3), atol=1e-12)
    assert np.allclose(F[..., 2], n)


def test_projection_is_the_closest_point(fitted):
    _, model = fitted("windscreen")
    rng = np.random.default_rng(4)
    uv_true = rng.uniform(-0.7, 0.7, size=(20, 2))
    n = model.normal(uv_true)
    off = rng.uniform(-0.02, 0.02, size=(20, 1))
    p = model.point(uv_true) + off * n
    proj = model.project(p)
    assert np.allclose(proj.uv, uv_true, atol=1e-7)
    assert np.allclose(proj.distance, off[:, 0], atol=1e-9)
    # brute force on a dense grid around the solution cannot do better
    g = np.linspace(-0.02, 0.02, 41)
    grid = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    for k in range(5):
        cand = model.point(proj.uv[k] + grid)
        assert np.min(np.linalg.norm(cand - p[k], axis=1)) >= abs(proj.distance[k]) - 1e-9


def test_extrapolation_is_reported(fitted):
    truth, model = fitted("plane")
    far = truth.point(np.array([0.0, 0.6]), np.array([0.0, 0.0]))  # 0.3 m beyond the edge
    proj = model.project(far)
    assert proj.in_domain.tolist() == [True, False]
    assert model.domain_distance(proj.uv)[1] > 0.2
    strict = SurfaceModel(SurfaceConfig(outside="raise"), model.frame, model.kernels, model.demo_points,
                          model.demo_quats)
    strict.project(far[:1])
    with pytest.raises(OutsideDomainError, match="demonstrated region"):
        strict.project(far)


def test_orientation_prior_matches_true_contact_orientation(fitted):
    truth, model = fitted("bumps")
    rng = np.random.default_rng(5)
    x = rng.uniform(-0.2, 0.2, 200)
    y = rng.uniform(-0.15, 0.15, 200)
    q = model.orientation(truth.point(x, y))
    err = np.degrees(Q.distance(q, tool_quats(truth, x, y)))
    print(f"prior error mean {err.mean():.3f} deg, p95 {np.percentile(err, 95):.3f}, max {err.max():.3f}")
    # a local average of K=8 demo orientations ~1.5 cm apart on a curved surface
    assert np.mean(err) < 1.0
    assert np.percentile(err, 95) < 2.5


def test_orientation_weights_formula():
    from scp_wbc.surface import OrientationPrior

    pts = np.array([[0.0, 0, 0], [0.01, 0, 0], [0.03, 0, 0], [0.2, 0, 0]])
    quats = Q.quat_from_rotvec(np.array([[0, 0, 0.0], [0, 0, 0.2], [0, 0, 0.4], [0, 0, 1.0]]))
    prior = OrientationPrior(pts, quats, k=3, d=0.05)
    idx, w = prior.weights(np.zeros(3))
    assert idx.tolist() == [0, 1, 2]
    assert np.allclose(w, [1.0, 0.8, 0.4])
    expected = Q.quat_from_rotvec(np.array([0, 0, (0.8 * 0.2 + 0.4 * 0.4) / 2.2]))
    assert Q.distance(prior(np.zeros(3)), expected) < 1e-9


def test_save_load_roundtrip(tmp_path, fitted):
    _, model = fitted("windscreen")
    path = tmp_path / "surf.npz"
    model.save(path)
    back = SurfaceModel.load(path)
    uv = np.random.default_rng(6).uniform(-1, 1, size=(30, 2))
    assert np.array_equal(back.point(uv), model.point(uv))
    assert back.config == model.config
    p = model.point(uv)
    assert np.allclose(back.orientation(p), model.orientation(p))
    with pytest.raises(ConfigError):
        SurfaceModel.load(tmp_path / "missing.npz")


def test_bad_inputs():
    with pytest.raises(SurfaceFitError, match="at least 3"):
        SurfaceModel.fit(np.zeros((0, 3)))
    line = np.linspace(0, 1, 50)[:, None] * np.array([1.0, 2.0, 0.5])
    with pytest.raises(SurfaceFitError, match="collinear"):
        SurfaceModel.fit(line + 1e-7 * np.random.default_rng(0).normal(size=line.shape))
    pts = np.random.default_rng(1).uniform(size=(20, 3)) * [1, 1, 0.01]
    bad = pts.copy()
    bad[3, 1] = np.nan
    with pytest.raises(SurfaceFitError, match="NaN"):
        SurfaceModel.fit(bad)
    with pytest.raises(SurfaceFitError, match="quaternions"):
        SurfaceModel.fit(pts, np.ones((19, 4)))
    with pytest.raises(SurfaceFitError, match="quaternions"):
        SurfaceModel.fit(pts, np.zeros((20, 4)))
    with pytest.raises(ConfigError):
        SurfaceModel.fit(pts, config=SurfaceConfig(grid=(1, 5)))


def test_non_unit_quaternions_are_normalised():
    truth = make_truth("plane")
    p, q = demo_data(truth, n=300, seed=2)
    scale = np.random.default_rng(0).uniform(0.5, 3.0, size=(len(q), 1))
    a = SurfaceModel.fit(p, q)
    b = SurfaceModel.fit(p, q * scale)
    x = p[:10]
    assert np.all(Q.distance(a.orientation(x), b.orientation(x)) < 1e-9)


def test_analytic_hessian_and_geometry(fitted):
    _, model = fitted("windscreen")
    rng = np.random.default_rng(12)
    uv = rng.uniform(-0.9, 0.9, size=(40, 2))
    S, g, H = model.kernels.evaluate(uv, hessian=True)
    eps = 1e-6
    for c in range(2):
        du = np.zeros(2)
        du[c] = eps
        _, gp = model.height_grad(uv + du)
        _, gm = model.height_grad(uv - du)
        assert np.allclose(H[:, :, c], (gp - gm) / (2 * eps), atol=1e-6 * max(1.0, np.abs(H).max()))
    assert np.allclose(H, np.swapaxes(H, 1, 2))
    P, J, n, F = model.geometry(uv)
    assert np.allclose(P, model.point(uv))
    assert np.allclose(n, model.normal(uv))
    assert np.allclose(F, model.tangent_frame(uv))
    assert np.allclose(J, model.point_jacobian(uv)[1])


def test_projection_converges_from_far_offsets(fitted):
    truth, model = fitted("bumps")
    rng = np.random.default_rng(13)
    x = rng.uniform(-0.2, 0.2, 200)
    y = rng.uniform(-0.15, 0.15, 200)
    p = truth.point(x, y) + rng.uniform(-0.05, 0.05, (200, 1)) * truth.normal(x, y)
    proj = model.project(p)
    _, J = model.point_jacobian(proj.uv)
    # first-order optimality: the offset is orthogonal to both tangents
    r = p - proj.point
    assert np.abs(np.einsum("kc,kca->ka", r, J)).max() < 1e-9
