"""Linear per-dimension normaliser fitted on the dataset: x_n = scale * x + offset.

Fitted min/max maps every dimension to [-1, 1] (the range DDPM sample clipping assumes).
A dimension whose range is below ``eps`` is centred and, for keys listed in ``narrow``
(actions), given the scale 2 / eps, so that any output in [-1, 1] stays within eps / 2 of the
constant; otherwise (inputs) it keeps unit scale, so unseen variation is not amplified. A
``min_range`` per key and dimension widens a narrower fitted range about its centre (an input
the demonstrations hardly vary then maps to a narrow band inside [-1, 1] instead of all of it).
Parameters live in buffers, so they are saved in the policy's ``state_dict`` and in checkpoints.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


class LinearNormalizer(nn.Module):
    """Per-key affine normaliser; keys are fixed at construction with their dimensions."""

    def __init__(self, dims: dict[str, int]):
        super().__init__()
        self.keys = sorted(dims)
        for k in self.keys:
            self.register_buffer(f"{k}_scale", torch.ones(dims[k]))
            self.register_buffer(f"{k}_offset", torch.zeros(dims[k]))

    def fit(self, data: dict[str, np.ndarray], eps: float = 1e-4, narrow: tuple[str, ...] = ("action",),
            min_range: dict[str, np.ndarray] | None = None) -> "LinearNormalizer":
        """Fit on ``data[key]`` arrays of shape (N, dim); ``min_range[key]`` (dim,): narrowest range per dimension."""
        for k in self.keys:
            x = np.asarray(data[k], dtype=np.float64).reshape(-1, self.scale(k).numel())
            lo, hi = x.min(axis=0), x.max(axis=0)
            if min_range is not None and k in min_range:
                floor = np.broadcast_to(np.asarray(min_range[k], dtype=np.float64), lo.shape)
                widen = hi - lo < floor  # only these change: the others keep their fit to the bit
                centre = (hi + lo) / 2
                lo, hi = np.where(widen, centre - floor / 2, lo), np.where(widen, centre + floor / 2, hi)
            rng = hi - lo
            small = rng < eps
            scale = np.where(small, 2.0 / eps if k in narrow else 1.0, 2.0 / np.where(small, 1.0, rng))
            offset = np.where(small, -scale * (hi + lo) / 2, -1.0 - scale * lo)
            self.scale(k).copy_(torch.as_tensor(scale, dtype=torch.float32))
            self.offset(k).copy_(torch.as_tensor(offset, dtype=torch.float32))
        return self

    def scale(self, key: str) -> torch.Tensor:
        return getattr(self, f"{key}_scale")

    def offset(self, key: str) -> torch.Tensor:
        return getattr(self, f"{key}_offset")

    def normalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        """(..., dim) raw -> normalised."""
        return x * self.scale(key) + self.offset(key)

    def unnormalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        """(..., dim) normalised -> raw."""
        return (x - self.offset(key)) / self.scale(key)
