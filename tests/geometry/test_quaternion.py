"""Quaternion toolkit: algebraic identities, double cover, Karcher mean."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from scp_wbc import quaternion as Q

finite = st.floats(-1.0, 1.0, allow_nan=False)
quat_st = st.tuples(finite, finite, finite, finite).filter(lambda v: np.linalg.norm(v) > 0.1)
rotvec_st = st.tuples(*(st.floats(-3.0, 3.0, allow_nan=False),) * 3).filter(lambda v: np.linalg.norm(v) < 3.0)


@settings(max_examples=200, deadline=None)
@given(quat_st)
def test_exp_log_roundtrip(v):
    q = Q.normalize(np.array(v))
    assert np.allclose(Q.exp(Q.log(q)), q, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(rotvec_st)
def test_log_exp_roundtrip(r):
    r = np.array(r) / 2.0  # |r| < 1.5 < pi/2: exp is injective there
    assert np.allclose(Q.log(Q.exp(r)), r, atol=1e-9)


def test_log_identity_is_zero():
    assert np.array_equal(Q.log(Q.IDENTITY), np.zeros(3))
    assert np.linalg.norm(Q.log(Q.exp(np.array([1e-12, 0, 0])))) < 1e-11


@settings(max_examples=200, deadline=None)
@given(quat_st, quat_st)
def test_mul_matches_scipy_and_distance_sign_invariant(a, b):
    qa, qb = Q.normalize(np.array(a)), Q.normalize(np.array(b))
    Rab = Rotation.from_quat(qa, scalar_first=True) * Rotation.from_quat(qb, scalar_first=True)
    assert np.allclose(Q.quat_to_matrix(Q.mul(qa, qb)), Rab.as_matrix(), atol=1e-9)
    d = Q.distance(qa, qb)
    assert np.isclose(d, Q.distance(-qa, qb), atol=1e-9)
    assert np.isclose(d, Q.distance(qa, -qb), atol=1e-9)
    expected = Rotation.from_quat(qa, scalar_first=True).inv() * Rotation.from_quat(qb, scalar_first=True)
    assert np.isclose(d, expected.magnitude(), atol=1e-6)
    assert 0.0 <= d <= np.pi + 1e-12


@settings(max_examples=100, deadline=None)
@given(quat_st)
def test_matrix_roundtrip_and_rotate(v):
    q = Q.normalize(np.array(v))
    R = Q.quat_to_matrix(q)
    q2 = Q.quat_from_matrix(R)
    assert Q.distance(q, q2) < 1e-7
    x = np.array([0.3, -0.2, 0.9])
    assert np.allclose(Q.rotate(q, x), R @ x, atol=1e-9)


def test_batched_shapes():
    rng = np.random.default_rng(0)
    q = Q.normalize(rng.normal(size=(5, 7, 4)))
    assert Q.mul(q, q).shape == (5, 7, 4)
    assert Q.log(q).shape == (5, 7, 3)
    assert Q.quat_to_matrix(q).shape == (5, 7, 3, 3)
    assert Q.quat_from_matrix(Q.quat_to_matrix(q)).shape == (5, 7, 4)
    assert Q.distance(q, q[:, :1]).shape == (5, 7)


def test_make_continuous_flips_signs():
    rng = np.random.default_rng(1)
    r = np.cumsum(rng.normal(scale=0.05, size=(50, 3)), axis=0)
    q = Q.exp(r)
    signs = rng.choice([-1.0, 1.0], size=50)
    qc = Q.make_continuous(q * signs[:, None])
    assert np.all(np.sum(qc[1:] * qc[:-1], axis=1) > 0)
    assert np.allclose(np.abs(np.sum(qc * q, axis=1)), 1.0)


@settings(max_examples=50, deadline=None)
@given(quat_st, quat_st, st.floats(0.0, 1.0))
def test_slerp_endpoints_and_geodesic(a, b, t):
    qa, qb = Q.normalize(np.array(a)), Q.normalize(np.array(b))
    assert Q.distance(Q.slerp(qa, qb, 0.0), qa) < 1e-6
    assert Q.distance(Q.slerp(qa, qb, 1.0), qb) < 1e-6
    qt = Q.slerp(qa, qb, t)
    d = Q.distance(qa, qb)
    assert np.isclose(Q.distance(qa, qt) + Q.distance(qt, qb), d, atol=1e-6)


def test_karcher_mean_single_axis_is_weighted_angle_mean():
    rng = np.random.default_rng(2)
    axis = np.array([0.2, -0.5, 0.8]) / np.linalg.norm([0.2, -0.5, 0.8])
    angles = rng.uniform(-1.0, 1.2, size=12)
    w = rng.uniform(0.1, 1.0, size=12)
    q = Q.quat_from_rotvec(angles[:, None] * axis)
    q *= rng.choice([-1.0, 1.0], size=12)[:, None]  # double cover must not matter
    mean = Q.karcher_mean(q, w)
    expected = Q.quat_from_rotvec(np.average(angles, weights=w) * axis)
    assert Q.distance(mean, expected) < 1e-9


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_karcher_mean_is_stationary(seed):
    rng = np.random.default_rng(seed)
    base = Q.normalize(rng.normal(size=4))
    q = Q.mul(Q.exp(rng.normal(scale=0.3, size=(8, 3))), base)
    w = rng.uniform(0.0, 1.0, size=8) + 1e-3
    m = Q.karcher_mean(q, w)
    grad = np.sum(w[:, None] * Q.log(Q.canonical(Q.mul(q, Q.conj(m)))), axis=0)
    assert np.linalg.norm(grad) < 1e-9
    # a perturbed mean has a larger cost
    cost = lambda c: np.sum(w * Q.distance(q, c) ** 2)
    assert cost(m) <= cost(Q.mul(Q.exp(rng.normal(scale=1e-3, size=3)), m))


def test_batched_karcher_matches_loop():
    rng = np.random.default_rng(3)
    q = Q.normalize(rng.normal(scale=0.2, size=(4, 6, 4)) + np.array([1.0, 0, 0, 0]))
    w = rng.uniform(0.1, 1, size=(4, 6))
    m = Q.karcher_mean(q, w)
    for b in range(4):
        assert Q.distance(m[b], Q.karcher_mean(q[b], w[b])) < 1e-9


def test_bad_inputs():
    with pytest.raises(Q.QuaternionError):
        Q.normalize(np.zeros(4))
    with pytest.raises(Q.QuaternionError):
        Q.normalize(np.array([np.nan, 0, 0, 1.0]))
    with pytest.raises(Q.QuaternionError):
        Q.mul(np.zeros(3), np.zeros(4))
    with pytest.raises(Q.QuaternionError):
        Q.karcher_mean(np.tile(Q.IDENTITY, (3, 1)), np.zeros(3))
    # non-unit input to the matrix conversion is normalised
    assert np.allclose(Q.quat_to_matrix(np.array([2.0, 0, 0, 0])), np.eye(3))
