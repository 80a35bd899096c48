"""Rotation representations for policy actions: 6-D (two rotation-matrix columns) <-> quaternion.

Quaternions are (w, x, y, z), unit. The 6-D representation of a rotation matrix R is
``[R[:, 0], R[:, 1]]`` (first two columns, world frame), continuous over SO(3)
(Zhou et al. 2019); it is mapped back by Gram-Schmidt orthonormalisation.
"""

from __future__ import annotations

import numpy as np


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (w, x, y, z) (normalised here) -> (..., 3, 3) rotation matrices."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    r = np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], axis=-1)
    return r.reshape(*q.shape[:-1], 3, 3)


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (w, x, y, z) with w >= 0."""
    r = np.asarray(r, dtype=np.float64)
    m = r.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)
    # candidates 4*w^2, 4*x^2, 4*y^2, 4*z^2: pick the largest for numerical stability
    diag = np.stack([tr, m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2], m[:, 1, 1] - m[:, 0, 0] - m[:, 2, 2],
                     m[:, 2, 2] - m[:, 0, 0] - m[:, 1, 1]], axis=1)
    best = np.argmax(diag, axis=1)
    q = np.empty((len(m), 4))
    for i, b in enumerate(best):
        a = m[i]
        s = 2.0 * np.sqrt(max(1.0 + diag[i, b], 1e-12))
        if b == 0:
            q[i] = [0.25 * s, (a[2, 1] - a[1, 2]) / s, (a[0, 2] - a[2, 0]) / s, (a[1, 0] - a[0, 1]) / s]
        elif b == 1:
            q[i] = [(a[2, 1] - a[1, 2]) / s, 0.25 * s, (a[0, 1] + a[1, 0]) / s, (a[0, 2] + a[2, 0]) / s]
        elif b == 2:
            q[i] = [(a[0, 2] - a[2, 0]) / s, (a[0, 1] + a[1, 0]) / s, 0.25 * s, (a[1, 2] + a[2, 1]) / s]
        else:
            q[i] = [(a[1, 0] - a[0, 1]) / s, (a[0, 2] + a[2, 0]) / s, (a[1, 2] + a[2, 1]) / s, 0.25 * s]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape(*r.shape[:-2], 4)


def matrix_to_rot6d(r: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 6): first column then second column."""
    r = np.asarray(r)
    return np.concatenate([r[..., :, 0], r[..., :, 1]], axis=-1)


def rot6d_to_matrix(d6: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt; raises ValueError for degenerate (parallel/zero) inputs."""
    d6 = np.asarray(d6, dtype=np.float64)
    a1, a2 = d6[..., :3], d6[..., 3:6]
    n1 = np.linalg.norm(a1, axis=-1, keepdims=True)
    b1 = a1 / np.maximum(n1, 1e-12)
    a2p = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    n2 = np.linalg.norm(a2p, axis=-1, keepdims=True)
    if np.any(n1 < 1e-9) or np.any(n2 < 1e-9) or not np.all(np.isfinite(d6)):
        raise ValueError("degenerate 6-D rotation (zero, parallel or non-finite columns)")
    b2 = a2p / n2
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-1)


def quat_to_rot6d(q: np.ndarray) -> np.ndarray:
    """(..., 4) (w, x, y, z) -> (..., 6)."""
    return matrix_to_rot6d(quat_to_matrix(q))


def rot6d_to_quat(d6: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 4) unit (w, x, y, z), w >= 0."""
    return matrix_to_quat(rot6d_to_matrix(d6))


def make_sign_consistent(q: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """(N, 4) quaternion sequence with signs flipped so consecutive entries have q_i . q_{i-1} >= 0;
    the first entry is made to agree with ``reference`` (4,) when given."""
    q = np.array(q, dtype=np.float64, copy=True)
    prev = None if reference is None else np.asarray(reference, dtype=np.float64)
    for i in range(len(q)):
        if prev is not None and np.dot(q[i], prev) < 0:
            q[i] = -q[i]
        prev = q[i]
    return q
