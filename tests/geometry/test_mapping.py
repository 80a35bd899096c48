"""SimilarityMapper (eq. joint_loss) and the directional histograms."""

from __future__ import annotations

import numpy as np
import pytest

from scp_wbc import quaternion as Q
from scp_wbc.mapping import MappingConfig, MappingError, SimilarityMapper
from scp_wbc.mapping import entropy as E
from scp_wbc.mapping.similarity import _Problem
from scp_wbc.sim.surfaces import Bump, BumpsParams, BumpsSurface
from scp_wbc.surface import SurfaceConfig, SurfaceModel

from .conftest import POSE, demo_data


def perturbed_stroke(truth, rng, n=16, length=0.16, centre=(0.0, 0.0), angle=None):
    """Intents along a stroke on ``truth``, pushed 5-20 mm off it along the normal."""
    th = rng.uniform(0, np.pi) if angle is None else angle
    t = np.linspace(-0.5, 0.5, n) * length
    x = centre[0] + t * np.cos(th)
    y = centre[1] + t * np.sin(th)
    return truth.point(x, y) + rng.uniform(0.005, 0.02, n)[:, None] * truth.normal(x, y)


@pytest.fixture(scope="module")
def ridge():
    truth = BumpsSurface((0.4, 0.3), POSE, BumpsParams(bumps=[Bump(center=(0, 0), height=0.03, sigma=(0.03, 1.0))],
                                                       saddle=0.0))
    p, q = demo_data(truth, seed=3)
    return truth, SurfaceModel.fit(p, q, SurfaceConfig(grid=(16, 12)))


def test_histogram_layout_and_entropy():
    J = 8
    assert np.allclose(E.bin_centres(J)[J // 2], np.pi / J)
    h = E.exact_histogram(np.array([0.01, 0.02, -0.01, np.pi - 1e-3]), J)
    assert h[J // 2] == 0.5 and h[J // 2 - 1] == 0.25 and h[J - 1] == 0.25
    assert np.isclose(E.entropy(np.full(J, 1.0 / J)), np.log(J))
    assert E.entropy(np.eye(J)[0]) == 0.0
    rng = np.random.default_rng(0)
    phi = rng.uniform(-np.pi, np.pi, 50)
    s = E.soft_histogram(phi, J, 25.0)
    assert np.isclose(s.sum(), 1.0)
    # a sharp soft histogram approaches the exact one
    assert np.abs(E.soft_histogram(E.bin_centres(J), J, 500.0) - np.full(J, 1 / J)).max() < 1e-6
    assert E.kl_divergence(s, s) == pytest.approx(0.0, abs=1e-12)
    assert E.kl_divergence(s, E.exact_histogram(phi, J)) > 0
    frame = np.eye(3)
    assert np.allclose(E.direction_angles(np.array([[0.0, 1.0, 5.0]]), frame), np.pi / 2)


@pytest.mark.parametrize("kind", ["plane", "bumps", "windscreen", "mesh"])
def test_mapped_points_lie_on_the_true_surface(kind, fitted):
    truth, model = fitted(kind)
    mapper = SimilarityMapper(model)
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(3):
        intents = perturbed_stroke(truth, rng)
        res = mapper.map(intents)
        _, _, d = truth.project(res.positions)
        worst = max(worst, np.abs(d).max())
        assert np.all(res.in_domain)
        assert res.quats.shape == (16, 4) and np.allclose(np.linalg.norm(res.quats, axis=1), 1.0)
        assert np.all((res.residual > 0.004) & (res.residual < 0.021))
    print(f"{kind}: worst distance of a mapped point to the true surface {worst * 1e3:.3f} mm")
    assert worst < 5e-4


def test_lambda_zero_is_the_closest_point(fitted):
    truth, model = fitted("windscreen")
    res = SimilarityMapper(model, MappingConfig(lam=0.0)).map(perturbed_stroke(truth, np.random.default_rng(2)))
    off = res.intents - res.positions
    cosang = np.abs(np.sum(off * res.normals, axis=1)) / np.linalg.norm(off, axis=1)
    assert np.degrees(np.arccos(np.clip(cosang, -1, 1))).max() < 0.5
    assert np.allclose(res.surface_offset, np.linalg.norm(off, axis=1), atol=1e-9)
    assert res.iterations == 0


def test_lambda_preserves_the_path_shape_across_a_ridge(ridge):
    truth, model = ridge
    rng = np.random.default_rng(11)
    cases = [perturbed_stroke(truth, rng, centre=(rng.uniform(-0.02, 0.02), 0.0), angle=rng.uniform(0.35, 0.9))
             for _ in range(8)]
    plain = SimilarityMapper(model, MappingConfig(lam=0.0))
    shaped = SimilarityMapper(model, MappingConfig(lam=1e-4))
    a = [plain.map(c) for c in cases]
    b = [shaped.map(c) for c in cases]
    kl0 = np.array([r.kl_exact for r in a])
    kl1 = np.array([r.kl_exact for r in b])
    print("exact KL, lambda=0:   ", np.round(kl0, 2), "sum", kl0.sum().round(2))
    print("exact KL, lambda=1e-4:", np.round(kl1, 2), "sum", kl1.sum().round(2))
    assert kl1.sum() < 0.7 * kl0.sum()
    assert all(rb.kl_soft < ra.kl_soft for ra, rb in zip(a, b))
    extra = np.array([rb.residual.mean() - ra.residual.mean() for ra, rb in zip(a, b)])
    print("mean distance cost (mm):", np.round(extra * 1e3, 3))
    assert np.all(extra >= -1e-9) and extra.max() < 5e-4
    for r in b:  # still on the true surface
        assert np.abs(truth.project(r.positions)[2]).max() < 5e-4


def test_analytic_gradient_matches_finite_differences(ridge):
    truth, model = ridge
    intents = perturbed_stroke(truth, np.random.default_rng(4), angle=0.6)
    proj = model.project(intents)
    prob = _Problem(model, intents, proj.frame, MappingConfig(lam=1e-4))
    theta = (proj.uv * prob.var_scale).ravel() + np.random.default_rng(5).normal(scale=0.5, size=32)
    _, g = prob.fun_grad(theta)
    eps = 1e-5
    fd = np.array([(prob.fun_grad(theta + eps * e)[0] - prob.fun_grad(theta - eps * e)[0]) / (2 * eps)
                   for e in np.eye(32)])
    assert np.abs(fd - g).max() < 1e-5 * max(1.0, np.abs(g).max())


def test_orientation_modes(fitted):
    truth, model = fitted("bumps")
    rng = np.random.default_rng(8)
    intents = perturbed_stroke(truth, rng)
    predicted = Q.normalize(rng.normal(size=(16, 4)))
    prior = SimilarityMapper(model).map(intents, predicted)
    assert np.all(Q.distance(prior.quats, model.orientation(prior.positions)) < 1e-9)
    pred = SimilarityMapper(model, MappingConfig(orientation="predicted")).map(intents, predicted)
    assert np.all(Q.distance(pred.quats, predicted) < 1e-9)
    half = SimilarityMapper(model, MappingConfig(orientation="blend", blend=0.5)).map(intents, predicted)
    d_prior, d_pred = Q.distance(half.quats, prior.quats), Q.distance(half.quats, predicted)
    assert np.allclose(d_prior, d_pred, atol=1e-7)


def test_warm_start_from_previous_segment(fitted):
    truth, model = fitted("windscreen")
    rng = np.random.default_rng(9)
    stroke = perturbed_stroke(truth, rng, n=24, length=0.24)
    mapper = SimilarityMapper(model)
    first = mapper.map(stroke[:16])
    cold = mapper.map(stroke[8:])
    warm = mapper.map(stroke[8:], previous=first)
    assert np.allclose(warm.positions, cold.positions, atol=1e-6)
    assert np.allclose(warm.positions[:8], first.positions[8:], atol=1e-3)


def test_bad_inputs(fitted):
    truth, model = fitted("plane")
    mapper = SimilarityMapper(model)
    intents = perturbed_stroke(truth, np.random.default_rng(0))
    bad = intents.copy()
    bad[3, 0] = np.nan
    with pytest.raises(MappingError, match="NaN"):
        mapper.map(bad)
    with pytest.raises(MappingError, match="at least two"):
        mapper.map(intents[:1])
    with pytest.raises(MappingError, match="shape"):
        mapper.map(intents[:, :2])
    with pytest.raises(MappingError, match="quaternions"):
        mapper.map(intents, np.ones((15, 4)))
    with pytest.raises(MappingError):
        mapper.map(intents, np.zeros((16, 4)))
    with pytest.raises(MappingError, match="predicted"):
        SimilarityMapper(model, MappingConfig(orientation="predicted")).map(intents)
    # two points: no inner point, the KL term is empty and the result is the projection
    two = mapper.map(intents[:2])
    assert np.allclose(two.positions, model.project(intents[:2]).point)
