import numpy as np
import pytest

from scp_wbc.policy.rotation import (make_sign_consistent, matrix_to_quat, quat_to_matrix, quat_to_rot6d,
                                     rot6d_to_matrix, rot6d_to_quat)


def _random_quats(n, seed=0):
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_quat_rot6d_round_trip():
    q = _random_quats(500)
    back = rot6d_to_quat(quat_to_rot6d(q))
    # same rotation: q and -q are equal
    dots = np.abs(np.sum(back * q, axis=1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-9)
    assert np.all(back[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(back, axis=1), 1.0, atol=1e-12)


def test_matrix_conventions():
    # 90 deg about z: (w, x, y, z) = (cos45, 0, 0, sin45)
    q = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    r = quat_to_matrix(q)
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(matrix_to_quat(r), q, atol=1e-12)
    rs = quat_to_matrix(_random_quats(50, 1))
    np.testing.assert_allclose(rs @ np.swapaxes(rs, 1, 2), np.broadcast_to(np.eye(3), rs.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rs), 1.0, atol=1e-12)


def test_rot6d_gram_schmidt_of_perturbed_input():
    r = quat_to_matrix(_random_quats(20, 2))
    d6 = np.concatenate([r[:, :, 0], r[:, :, 1]], axis=1) * 3.0 + 1e-3
    out = rot6d_to_matrix(d6)
    np.testing.assert_allclose(out @ np.swapaxes(out, 1, 2), np.broadcast_to(np.eye(3), out.shape), atol=1e-12)
    np.testing.assert_allclose(out, r, atol=2e-3)
    with pytest.raises(ValueError):
        rot6d_to_matrix(np.array([1.0, 0, 0, 2.0, 0, 0]))


def test_sign_consistency():
    q = _random_quats(1, 3)[0]
    seq = np.stack([q, -q, q, -q])
    out = make_sign_consistent(seq, reference=-q)
    assert np.all(out @ (-q) > 0)
