"""Unit-quaternion toolkit, (w, x, y, z) order, vectorised over leading batch dimensions.

Conventions used across the project:

* Hamilton product; ``q`` rotates body vectors into the world, ``R(q) v_body = v_world``.
* ``log(q)`` returns the 3-vector ``theta/2 * axis`` (the paper's ``log^q``), so the rotation
  vector is ``2 log(q)`` and the geodesic distance between two orientations is
  ``2 ||log(q1 * conj(q2))||`` in rad (with the shorter of the two double-cover representatives).
* World angular velocity ``omega``: ``dq/dt = 0.5 * (0, omega) * q``.

Rotation-matrix conversion uses :mod:`scipy.spatial.transform.Rotation` (scalar-first),
everything else is plain numpy.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "QuaternionError",
    "normalize",
    "mul",
    "conj",
    "log",
    "exp",
    "canonical",
    "distance",
    "slerp",
    "make_continuous",
    "rotate",
    "quat_from_matrix",
    "quat_to_matrix",
    "quat_from_rotvec",
    "quat_to_rotvec",
    "karcher_mean",
    "IDENTITY",
]

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
_EPS = 1e-12


class QuaternionError(ValueError):
    """Invalid quaternion input (wrong shape, zero norm, NaN)."""


def _as_quat(q: np.ndarray, name: str = "q") -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,):
        raise QuaternionError(f"{name}: expected shape (..., 4) quaternion(s) (w, x, y, z), got {q.shape}")
    return q


def normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion(s) ``q / ||q||``; raises :class:`QuaternionError` on zero norm or NaN."""
    q = _as_quat(q)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(q)):
        raise QuaternionError("quaternion contains NaN or inf")
    if np.any(n < 1e-9):
        raise QuaternionError("quaternion with (near) zero norm cannot be normalised")
    return q / n


def mul(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Hamilton product ``q1 * q2`` (broadcasting over leading dimensions)."""
    q1 = _as_quat(q1, "q1")
    q2 = _as_quat(q2, "q2")
    # (q1 * q2)_j = sum_{i,k} T[i, k, j] q1_i q2_k, evaluated as two matrix products
    A = (q1 @ _MUL_TENSOR).reshape(q1.shape[:-1] + (4, 4))  # (..., k, j)
    return (q2[..., None, :] @ A)[..., 0, :]


def _mul_tensor() -> np.ndarray:
    T = np.zeros((4, 4, 4))
    for i, k, j, sign in [(0, 0, 0, 1), (1, 1, 0, -1), (2, 2, 0, -1), (3, 3, 0, -1),
                          (0, 1, 1, 1), (1, 0, 1, 1), (2, 3, 1, 1), (3, 2, 1, -1),
                          (0, 2, 2, 1), (1, 3, 2, -1), (2, 0, 2, 1), (3, 1, 2, 1),
                          (0, 3, 3, 1), (1, 2, 3, 1), (2, 1, 3, -1), (3, 0, 3, 1)]:
        T[i, k, j] = sign
    return T.reshape(4, 16)


_MUL_TENSOR = _mul_tensor()


def conj(q: np.ndarray) -> np.ndarray:
    """Conjugate ``(w, -x, -y, -z)`` (the inverse of a unit quaternion)."""
    q = _as_quat(q)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def canonical(q: np.ndarray) -> np.ndarray:
    """Double-cover representative with ``w >= 0`` (the same rotation)."""
    q = _as_quat(q)
    return np.where(q[..., :1] < 0.0, -q, q)


def log(q: np.ndarray) -> np.ndarray:
    """Logarithmic map ``log^q`` of unit quaternion(s): ``(...,4) -> (...,3)``.

    ``log(q) = arccos(w) * v / ||v||`` with ``v = (x, y, z)`` (0 for the identity). The sign of
    ``q`` is respected (``log(-q) != log(q)``); apply :func:`canonical` first for the shortest
    rotation. ``exp(log(q)) == q`` for every unit ``q``.
    """
    q = _as_quat(q)
    w = np.clip(q[..., 0], -1.0, 1.0)
    v = q[..., 1:]
    nv2 = np.einsum("...i,...i->...", v, v)
    if np.all(nv2 > 1e-200):  # fast path: no underflow, no exact identity
        nv = np.sqrt(nv2)
        return v * (np.arctan2(nv, w) / nv)[..., None]
    # scaled norm/axis: robust for tiny (sub-normal squared) vector parts
    m = np.max(np.abs(v), axis=-1)
    vm = v / np.where(m > 0, m, 1.0)[..., None]
    nvm = np.linalg.norm(vm, axis=-1)
    axis = vm / np.where(nvm > 0, nvm, 1.0)[..., None]
    nv = m * nvm
    # theta = atan2(|v|, w) is accurate near 0 and pi
    theta = np.arctan2(nv, w)
    out = theta[..., None] * axis
    # near the identity theta/|v| -> 1/w: log = v / w to first order
    near_id = (nv < 1e-9) & (w > 0)
    if np.any(near_id):
        out = np.where(near_id[..., None], v / np.where(w > 0, w, 1.0)[..., None], out)
    # at -identity the axis is undefined: x is used, log(-1) = (pi, 0, 0)
    degenerate = (m == 0) & (w < 0)
    if np.any(degenerate):
        out = np.where(degenerate[..., None], np.array([np.pi, 0.0, 0.0]), out)
    return out


def exp(r: np.ndarray) -> np.ndarray:
    """Exponential map ``(...,3) -> (...,4)``: ``(cos|r|, sin|r| r/|r|)`` (rotation by ``2|r|``)."""
    r = np.asarray(r, dtype=float)
    if r.shape[-1:] != (3,):
        raise QuaternionError(f"exp: expected shape (..., 3), got {r.shape}")
    n = np.sqrt(np.einsum("...i,...i->...", r, r))
    # sin(n)/n with its exact small-angle limit 1
    small = n < 1e-8
    s = np.where(small, 1.0 - n * n / 6.0, np.sin(n) / np.where(small, 1.0, n))
    out = np.empty(r.shape[:-1] + (4,))
    out[..., 0] = np.cos(n)
    out[..., 1:] = r * s[..., None]
    return out


def distance(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Geodesic distance ``2 ||log^q(q1 * conj(q2))||`` in rad, in ``[0, pi]`` (sign-invariant)."""
    d = canonical(mul(q1, conj(q2)))
    # 2 * atan2(|v|, w) with w >= 0 is the rotation angle.
    return 2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.clip(d[..., 0], -1.0, 1.0))


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc; ``t`` in [0, 1] broadcasts."""
    q0 = _as_quat(q0, "q0")
    q1 = _as_quat(q1, "q1")
    t = np.asarray(t, dtype=float)
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0.0, -q1, q1)
    r = log(mul(q1, conj(q0)))  # half-angle vector of the relative rotation (w >= 0)
    return mul(exp(r * t[..., None] if t.ndim else r * t), q0)


def make_continuous(q: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """Sign-consistent copy of a sequence ``(T, 4)``: ``dot(q[k], q[k-1]) >= 0`` for every k.

    If ``reference`` (4,) is given, ``q[0]`` is first put on its hemisphere.
    """
    q = _as_quat(q).copy()
    if q.ndim != 2:
        raise QuaternionError(f"make_continuous: expected a (T, 4) sequence, got {q.shape}")
    if q.shape[0] == 0:
        return q
    if reference is not None and np.dot(q[0], _as_quat(reference, "reference")) < 0:
        q[0] = -q[0]
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    # flip count parity: each negative dot toggles the sign of everything after it
    flips = np.cumsum(dots < 0) % 2
    q[1:] *= np.where(flips == 1, -1.0, 1.0)[:, None]
    return q


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vector(s) ``v`` (...,3) by unit quaternion(s) ``q`` (...,4)."""
    q = _as_quat(q)
    v = np.asarray(v, dtype=float)
    u = q[..., 1:]
    w = q[..., :1]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Rotation matrix/matrices ``(...,3,3)`` -> unit quaternion(s) ``(...,4)`` (w, x, y, z), w >= 0."""
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise QuaternionError(f"quat_from_matrix: expected (..., 3, 3), got {R.shape}")
    flat = R.reshape(-1, 3, 3)
    q = Rotation.from_matrix(flat).as_quat(scalar_first=True)
    return canonical(q).reshape(R.shape[:-2] + (4,))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternion(s) ``(...,4)`` (w, x, y, z) -> rotation matrices ``(...,3,3)`` (normalises)."""
    q = normalize(q)
    flat = q.reshape(-1, 4)
    R = Rotation.from_quat(flat, scalar_first=True).as_matrix()
    return R.reshape(q.shape[:-1] + (3, 3))


def quat_from_rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vector(s) (axis * angle, rad) -> quaternion(s): ``exp(r / 2)``."""
    return exp(0.5 * np.asarray(r, dtype=float))


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Quaternion(s) -> shortest rotation vector(s) ``2 log(canonical(q))`` (rad)."""
    return 2.0 * log(canonical(q))


def karcher_mean(
    quats: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    init: np.ndarray | None = None,
    tol: float = 1e-10,
    max_iter: int = 100,
) -> np.ndarray:
    """Weighted intrinsic (Karcher) mean on S^3, eq. (weighted_orientation) of the paper.

    Minimises ``sum_i w_i || 2 log^q(q_i * conj(q_D)) ||^2`` over ``q_D`` by Gauss-Newton
    iterations on the manifold: ``q_D <- exp(sum_i w_i log(q_i conj(q_D)) / sum_i w_i) * q_D``
    (each ``q_i conj(q_D)`` taken with ``w >= 0`` so the double cover is handled), until the
    update's rotation angle is below ``tol`` rad or ``max_iter`` iterations.

    Args:
        quats: ``(..., K, 4)`` orientations; leading dims are independent problems.
        weights: ``(..., K)`` non-negative weights (default uniform). Each problem needs a
            positive total weight.
        init: ``(..., 4)`` start (default: the weighted chordal mean of the sign-aligned inputs).
        tol: stopping threshold on the update angle (rad).
        max_iter: iteration cap.

    Returns:
        ``(..., 4)`` unit mean quaternion(s), ``w >= 0``.
    """
    q = normalize(quats)
    if q.ndim < 2 or q.shape[-2] == 0:
        raise QuaternionError(f"karcher_mean: expected (..., K, 4) with K >= 1, got {q.shape}")
    if weights is None:
        w = np.ones(q.shape[:-1])
    else:
        w = np.broadcast_to(np.asarray(weights, dtype=float), q.shape[:-1])
    if np.any(~np.isfinite(w)) or np.any(w < 0):
        raise QuaternionError("karcher_mean: weights must be finite and non-negative")
    wsum = w.sum(axis=-1)
    if np.any(wsum <= 0):
        raise QuaternionError("karcher_mean: weights sum to zero")
    wn = w / wsum[..., None]
    if init is None:
        # chordal mean of the quaternions on the hemisphere of the heaviest one: within
        # O(dispersion^3) of the intrinsic mean, so few Gauss-Newton steps remain
        idx = np.argmax(w, axis=-1)
        ref = np.take_along_axis(q, idx[..., None, None], axis=-2)
        signs = np.where(np.sum(q * ref, axis=-1, keepdims=True) < 0, -1.0, 1.0)
        chord = np.sum(wn[..., None] * signs * q, axis=-2)
        norm = np.linalg.norm(chord, axis=-1, keepdims=True)
        mean = np.where(norm > 1e-6, chord / np.maximum(norm, 1e-300), ref[..., 0, :])
    else:
        mean = normalize(np.broadcast_to(init, q.shape[:-2] + (4,)))
    # right multiplication by conj(mean) as a matrix product: (q_i * c)_j = sum_k B[.., i, j, k] c_k
    B = np.swapaxes((q @ _MUL_TENSOR).reshape(q.shape + (4,)), -1, -2)  # (..., K, 4, 4)
    flip = np.array([1.0, -1.0, -1.0, -1.0])
    wcol = wn[..., None]
    for _ in range(max_iter):
        rel = (B @ (mean * flip)[..., None, :, None])[..., 0]  # q_i * conj(mean), (..., K, 4)
        rel *= np.copysign(1.0, rel[..., :1])  # shorter arc
        v = rel[..., 1:]
        nv = np.sqrt(np.einsum("...i,...i->...", v, v))
        scale = np.arctan2(nv, rel[..., 0]) / np.where(nv > 1e-300, nv, 1.0)
        scale = np.where(nv > 1e-300, scale, 1.0)
        step = np.sum(wcol * v * scale[..., None], axis=-2)  # weighted mean of log(rel)
        mean = mul(exp(step), mean)
        mean /= np.linalg.norm(mean, axis=-1, keepdims=True)
        if np.max(np.einsum("...i,...i->...", step, step)) < (0.5 * tol) ** 2:
            break
    return canonical(mean)
