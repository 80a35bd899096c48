"""Directional histograms and entropies of a discrete path (Section III-A).

Bin layout. Directions live in a surface tangent plane with orthonormal basis (t_x, t_y)
(the :meth:`scp_wbc.surface.SurfaceModel.tangent_frame` columns 0 and 1, t_x along dP/du).
A difference vector ``dp`` is projected, ``a = (t_x^T dp, t_y^T dp)``, and its angle
``phi = atan2(a_y, a_x)`` falls into one of J equal bins; bin j covers
``[-pi + 2 pi j / J, -pi + 2 pi (j + 1) / J)`` (centre ``-pi + 2 pi (j + 1/2) / J``).

* exact histogram (eq. P^(j)): the proportion of difference vectors in each bin (indicator);
* soft histogram: each vector spreads over the bins with von Mises weights
  ``exp(kappa cos(phi - phi_j)) / sum_l exp(kappa cos(phi - phi_l))`` (differentiable);
* entropy ``H = -sum_j P^(j) log P^(j)``; KL divergences use histograms mixed with the uniform
  distribution, ``(1 - eps) P + eps / J``, so empty bins stay finite.
"""

from __future__ import annotations

import numpy as np


def bin_centres(n_bins: int) -> np.ndarray:
    """Bin centre angles (J,) in rad."""
    return -np.pi + 2.0 * np.pi * (np.arange(n_bins) + 0.5) / n_bins


def direction_angles(dp: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Angles (...,) of difference vectors ``dp`` (..., 3) in the tangent plane of ``frame``
    (..., 3, 3) (columns t_x, t_y, n; broadcasts)."""
    ax = np.einsum("...c,...c->...", dp, frame[..., :, 0])
    ay = np.einsum("...c,...c->...", dp, frame[..., :, 1])
    return np.arctan2(ay, ax)


def exact_histogram(phi: np.ndarray, n_bins: int) -> np.ndarray:
    """Indicator histogram (J,) of angles ``phi`` (K,): eq. (P^(j)) (sums to 1)."""
    idx = np.floor((np.asarray(phi) + np.pi) / (2.0 * np.pi) * n_bins).astype(int) % n_bins
    return np.bincount(idx.ravel(), minlength=n_bins) / max(idx.size, 1)


def soft_assign(phi: np.ndarray, n_bins: int, kappa: float) -> np.ndarray:
    """Von Mises soft assignment (..., J) of angles (...,) to the bins (rows sum to 1)."""
    logits = kappa * np.cos(np.asarray(phi)[..., None] - bin_centres(n_bins))
    logits -= logits.max(axis=-1, keepdims=True)
    e = np.exp(logits)
    return e / e.sum(axis=-1, keepdims=True)


def soft_histogram(phi: np.ndarray, n_bins: int, kappa: float) -> np.ndarray:
    """Soft histogram (J,) of angles (K,)."""
    return soft_assign(phi, n_bins, kappa).mean(axis=0)


def entropy(hist: np.ndarray) -> float:
    """Directional entropy ``-sum P log P`` (nats) of a histogram (J,)."""
    p = np.asarray(hist, float)
    nz = p > 0
    return float(-np.sum(p[nz] * np.log(p[nz])))


def smoothed(hist: np.ndarray, eps: float) -> np.ndarray:
    """``(1 - eps) P + eps / J``."""
    return (1.0 - eps) * hist + eps / hist.shape[-1]


def kl_divergence(p: np.ndarray, q: np.ndarray, eps: float = 1e-3) -> np.ndarray:
    """``KL(p || q)`` over the last axis of smoothed histograms (nats)."""
    ps, qs = smoothed(p, eps), smoothed(q, eps)
    return np.sum(ps * np.log(ps / qs), axis=-1)
