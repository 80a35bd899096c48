"""Observation encoders: a GroupNorm ResNet-18 per camera and an MLP for proprioception.

The ResNet-18 (BasicBlocks 2-2-2-2, stage widths w, 2w, 4w, 8w) uses GroupNorm instead of
BatchNorm and is trained from scratch (Chi et al.); its feature map is pooled by a spatial
softmax (expected keypoint coordinates) or global average pooling, then projected linearly.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def _gn(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(max(1, channels // 16), channels)


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with GroupNorm and a residual connection."""

    def __init__(self, c_in: int, c_out: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.norm1 = _gn(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.norm2 = _gn(c_out)
        self.down = None
        if stride != 1 or c_in != c_out:
            self.down = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), _gn(c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.norm1(self.conv1(x)))
        y = self.norm2(self.conv2(y))
        return F.relu(y + (x if self.down is None else self.down(x)))


class SpatialSoftmax(nn.Module):
    """(B, C, H, W) -> (B, 2K): expected (x, y) in [-1, 1] of K keypoint heat maps."""

    def __init__(self, channels: int, num_keypoints: int):
        super().__init__()
        self.proj = nn.Conv2d(channels, num_keypoints, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, _, h, w = x.shape
        heat = self.proj(x).flatten(2).softmax(-1)  # (B, K, HW)
        ys = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype)
        gy, gx = torch.meshgrid(ys, xs, indexing="ij")
        ex = (heat * gx.reshape(1, 1, -1)).sum(-1)
        ey = (heat * gy.reshape(1, 1, -1)).sum(-1)
        return torch.stack([ex, ey], dim=-1).reshape(b, -1)


class ResNet18GN(nn.Module):
    """GroupNorm ResNet-18 image encoder: (B, 3, H, W) in [-1, 1] -> (B, feature_dim)."""

    def __init__(self, width: int = 64, feature_dim: int = 64, pooling: str = "spatial_softmax",
                 num_keypoints: int = 32):
        super().__init__()
        w = width
        self.stem = nn.Sequential(nn.Conv2d(3, w, 7, 2, 3, bias=False), _gn(w), nn.ReLU(inplace=True),
                                  nn.MaxPool2d(3, 2, 1))
        layers, c = [], w
        for i, c_out in enumerate((w, 2 * w, 4 * w, 8 * w)):
            stride = 1 if i == 0 else 2
            layers += [BasicBlock(c, c_out, stride), BasicBlock(c_out, c_out)]
            c = c_out
        self.layers = nn.Sequential(*layers)
        if pooling == "spatial_softmax":
            self.pool = SpatialSoftmax(c, num_keypoints)
            pooled = 2 * num_keypoints
        elif pooling == "avg":
            self.pool = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten())
            pooled = c
        else:
            raise ValueError(f"unknown pooling {pooling!r}")
        self.out = nn.Linear(pooled, feature_dim)
        self.feature_dim = feature_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.pool(self.layers(self.stem(x))))


class ProprioMLP(nn.Module):
    """(..., d_in) proprioceptive vector -> (..., d_out) with two hidden Mish layers."""

    def __init__(self, d_in: int, hidden: int, d_out: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(d_in, hidden), nn.Mish(), nn.Linear(hidden, hidden), nn.Mish(),
                                 nn.Linear(hidden, d_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def random_crop(images: torch.Tensor, crop: tuple[int, int], offsets: torch.Tensor) -> torch.Tensor:
    """Crop (B, C, H, W) at per-sample top-left ``offsets`` (B, 2) int (row, col) to ``crop`` (h, w)."""
    h, w = crop
    b = images.shape[0]
    rows = offsets[:, 0].view(b, 1) + torch.arange(h, device=images.device).view(1, h)
    cols = offsets[:, 1].view(b, 1) + torch.arange(w, device=images.device).view(1, w)
    bi = torch.arange(b, device=images.device).view(b, 1, 1)
    # gather (B, C, h, w) via advanced indexing on the spatial dims
    out = images.permute(0, 2, 3, 1)[bi, rows.view(b, h, 1), cols.view(b, 1, w)]
    return out.permute(0, 3, 1, 2)


def center_crop(images: torch.Tensor, crop: tuple[int, int]) -> torch.Tensor:
    """Centre crop (B, C, H, W) to ``crop`` (h, w)."""
    h, w = crop
    top = (images.shape[-2] - h) // 2
    left = (images.shape[-1] - w) // 2
    return images[..., top:top + h, left:left + w]
