"""Gaussian-kernel height function S(u, v), eqs. (surface_state) and (gaussian_kernel).

``S(u, v) = sum_ij m_ij(u, v) psi_ij(u, v) / sum_ij psi_ij(u, v)`` with
``psi_ij = exp(-h_ij ||(u, v) - c_ij||^2)`` on an ``N x M`` grid of centres ``c_ij`` covering
``[-1, 1]^2``. With ``local_model="constant"`` ``m_ij = w_ij`` (exactly eq. surface_state);
with ``local_model="linear"`` each kernel carries the local linear model of locally weighted
regression, ``m_ij(u, v) = w_ij + a_ij^T ((u, v) - c_ij)`` (the paper's ``w_ij`` are then the
local models' values at their centres).

Fitting (``fit``):
* ``"joint"``: all local models are estimated together by ridge-regularised least squares on
  the normalised blend (unbiased for curved surfaces at a given grid);
* ``"local"``: classical LWR, each local model fitted independently by kernel-weighted ridge
  regression (smooths curvature by about ``kappa * sigma^2 / 2``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class KernelSurface:
    """Kernel centres (K, 2), bandwidths h (K,), weights w (K,) m, slopes a (K, 2) m per unit (u, v)."""

    centres: np.ndarray
    bandwidth: np.ndarray
    weights: np.ndarray
    slopes: np.ndarray

    def _basis(self, uv: np.ndarray):
        d = uv[..., None, :] - self.centres  # (..., K, 2)
        psi = np.exp(-self.bandwidth * np.einsum("...kc,...kc->...k", d, d))
        total = psi.sum(axis=-1)
        total = np.maximum(total, 1e-300)
        return d, psi, total

    def evaluate(self, uv: np.ndarray, grad: bool = False, hessian: bool = False):
        """S at (u, v) (..., 2) -> (...,) m; with ``grad`` also (dS/du, dS/dv) (..., 2); with
        ``hessian`` also the second derivatives (..., 2, 2) (all analytic).

        With ``A = sum psi m``, ``B = sum psi``: ``S = A / B``, ``S_a = sum(psi_a (m - S) + psi m_a) / B``
        and ``S_ab = sum(psi_ab (m - S) + psi_a (m_b - S_b) + psi_b (m_a - S_a)) / B``, where
        ``psi_u = -2 h du psi``, ``psi_uu = (4 h^2 du^2 - 2 h) psi``, ``psi_uv = 4 h^2 du dv psi``.
        """
        uv = np.asarray(uv, float)
        du = uv[..., 0:1] - self.centres[:, 0]  # (..., K)
        dv = uv[..., 1:2] - self.centres[:, 1]
        h = self.bandwidth
        au, av = self.slopes[:, 0], self.slopes[:, 1]
        psi = np.exp(-h * (du * du + dv * dv))
        B = np.maximum(psi.sum(axis=-1), 1e-300)
        m = self.weights + du * au + dv * av
        S = (psi * m).sum(axis=-1) / B
        if not (grad or hessian):
            return S
        r = m - S[..., None]
        hpdu = (h * du) * psi  # -psi_u / 2
        hpdv = (h * dv) * psi
        t1 = hpdu * r
        t2 = hpdv * r
        Su = (psi @ au - 2.0 * t1.sum(axis=-1)) / B
        Sv = (psi @ av - 2.0 * t2.sum(axis=-1)) / B
        g = np.stack([Su, Sv], axis=-1)
        if not hessian:
            return S, g
        hpr = ((h * psi) * r).sum(axis=-1)
        su, sv = hpdu.sum(axis=-1), hpdv.sum(axis=-1)
        hdu, hdv = h * du, h * dv
        Suu = 4.0 * (hdu * t1).sum(-1) - 2.0 * hpr - 4.0 * (hpdu @ au - Su * su)
        Svv = 4.0 * (hdv * t2).sum(-1) - 2.0 * hpr - 4.0 * (hpdv @ av - Sv * sv)
        Suv = 4.0 * (hdv * t1).sum(-1) - 2.0 * (hpdu @ av - Sv * su) - 2.0 * (hpdv @ au - Su * sv)
        H = np.stack([np.stack([Suu, Suv], -1), np.stack([Suv, Svv], -1)], -2) / B[..., None, None]
        return S, g, H

    def design(self, uv: np.ndarray, local_model: str) -> np.ndarray:
        """Design matrix of the normalised blend: (Q, K) constant or (Q, 3K) linear models."""
        d, psi, total = self._basis(uv)
        phi = psi / total[:, None]
        if local_model == "constant":
            return phi
        return np.concatenate([phi, phi * d[..., 0], phi * d[..., 1]], axis=1)


def kernel_grid(n_u: int, n_v: int, bandwidth_factor: float) -> tuple[np.ndarray, np.ndarray]:
    """Centres on an ``n_u x n_v`` grid over [-1, 1]^2 and equal bandwidths
    ``h = 1 / (2 (f * sqrt(du dv))^2)`` (du, dv: grid spacings, f: ``bandwidth_factor``)."""
    cu = np.linspace(-1.0, 1.0, n_u)
    cv = np.linspace(-1.0, 1.0, n_v)
    centres = np.stack(np.meshgrid(cu, cv, indexing="ij"), axis=-1).reshape(-1, 2)
    sigma = bandwidth_factor * np.sqrt((2.0 / (n_u - 1)) * (2.0 / (n_v - 1)))
    return centres, np.full(len(centres), 1.0 / (2.0 * sigma**2))


def fit_kernel_surface(uv: np.ndarray, heights: np.ndarray, n_u: int, n_v: int, bandwidth_factor: float,
                       ridge: float, local_model: str = "linear", fit: str = "joint") -> KernelSurface:
    """Fit S to samples ``heights`` (Q,) m at ``uv`` (Q, 2) (see module doc for the options).

    ``ridge`` is relative: the penalty is ``ridge * mean(diag(A^T A))`` on the normal equations.
    """
    centres, h = kernel_grid(n_u, n_v, bandwidth_factor)
    K = len(centres)
    ks = KernelSurface(centres, h, np.zeros(K), np.zeros((K, 2)))
    uv = np.asarray(uv, float)
    z = np.asarray(heights, float)
    if fit == "joint":
        A = ks.design(uv, local_model)
        G = A.T @ A
        lam = ridge * max(float(np.mean(np.diag(G))), 1e-12)
        theta = np.linalg.solve(G + lam * np.eye(G.shape[0]), A.T @ z)
        ks.weights = theta[:K].copy()
        if local_model == "linear":
            ks.slopes = np.stack([theta[K:2 * K], theta[2 * K:]], axis=1)
        return ks
    # classical LWR: per-kernel weighted ridge regression of z on [1, u - cu, v - cv]
    d = uv[None, :, :] - centres[:, None, :]  # (K, Q, 2)
    psi = np.exp(-h[:, None] * np.sum(d * d, axis=-1))  # (K, Q)
    if local_model == "constant":
        sw = psi.sum(axis=1)
        lam = ridge * max(float(sw.mean()), 1e-12)
        ks.weights = (psi @ z) / (sw + lam)
        return ks
    X = np.concatenate([np.ones(d.shape[:2] + (1,)), d], axis=-1)  # (K, Q, 3)
    G = np.einsum("kq,kqa,kqb->kab", psi, X, X)
    lam = ridge * max(float(np.mean(np.einsum("kaa->ka", G))), 1e-12)
    b = np.einsum("kq,kqa,q->ka", psi, X, z)
    theta = np.linalg.solve(G + lam * np.eye(3), b[..., None])[..., 0]
    ks.weights = theta[:, 0].copy()
    ks.slopes = theta[:, 1:].copy()
    return ks
