"""Conditional 1-D temporal U-Net with FiLM conditioning (the denoiser of Chi et al.'s CNN policy).

Input: noisy action sequence (B, T, A); conditioning: diffusion step (B,) and a global
observation feature (B, D). Each residual block modulates its first convolution's output by a
per-channel scale and bias predicted from [step embedding, observation feature].
"""

from __future__ import annotations

import math

import torch
from torch import nn


class SinusoidalStepEmbedding(nn.Module):
    """(B,) diffusion steps -> (B, dim) sinusoidal features."""

    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / (half - 1))
        x = t.float()[:, None] * freqs[None, :]
        return torch.cat([x.sin(), x.cos()], dim=-1)


class Conv1dBlock(nn.Module):
    """Conv1d -> GroupNorm -> Mish."""

    def __init__(self, c_in: int, c_out: int, kernel: int, groups: int):
        super().__init__()
        self.net = nn.Sequential(nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2), nn.GroupNorm(groups, c_out),
                                 nn.Mish())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class FiLMResidualBlock1D(nn.Module):
    """Two conv blocks; the first's output is scaled and shifted by FiLM from ``cond``."""

    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel: int, groups: int):
        super().__init__()
        self.block1 = Conv1dBlock(c_in, c_out, kernel, groups)
        self.block2 = Conv1dBlock(c_out, c_out, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()
        self.c_out = c_out

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        y = self.block1(x)
        scale, bias = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        y = self.block2(scale * y + bias)
        return y + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """Noise predictor eps(A^k, k, obs): (B, T, A), (B,), (B, D) -> (B, T, A)."""

    def __init__(self, action_dim: int, global_cond_dim: int, step_embed_dim: int = 128,
                 down_dims: list[int] | tuple[int, ...] = (256, 512, 1024), kernel_size: int = 5, n_groups: int = 8):
        super().__init__()
        self.step_emb = nn.Sequential(SinusoidalStepEmbedding(step_embed_dim),
                                      nn.Linear(step_embed_dim, 4 * step_embed_dim), nn.Mish(),
                                      nn.Linear(4 * step_embed_dim, step_embed_dim))
        cond_dim = step_embed_dim + global_cond_dim
        dims = [action_dim, *down_dims]
        k, g = kernel_size, n_groups
        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
            last = i == len(down_dims) - 1
            self.down.append(nn.ModuleList([
                FiLMResidualBlock1D(a, b, cond_dim, k, g), FiLMResidualBlock1D(b, b, cond_dim, k, g),
                nn.Identity() if last else nn.Conv1d(b, b, 3, 2, 1)]))
        mid = down_dims[-1]
        self.mid = nn.ModuleList([FiLMResidualBlock1D(mid, mid, cond_dim, k, g),
                                  FiLMResidualBlock1D(mid, mid, cond_dim, k, g)])
        self.up = nn.ModuleList()
        rev = list(down_dims)[::-1]
        for i, (a, b) in enumerate(zip(rev[:-1], rev[1:])):
            self.up.append(nn.ModuleList([
                FiLMResidualBlock1D(2 * a, b, cond_dim, k, g), FiLMResidualBlock1D(b, b, cond_dim, k, g),
                nn.ConvTranspose1d(b, b, 4, 2, 1)]))
        self.final = nn.Sequential(Conv1dBlock(down_dims[0], down_dims[0], k, g),
                                   nn.Conv1d(down_dims[0], action_dim, 1))

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor, global_cond: torch.Tensor) -> torch.Tensor:
        x = sample.transpose(1, 2)  # (B, A, T)
        cond = torch.cat([self.step_emb(timestep), global_cond], dim=-1)
        skips = []
        for res1, res2, down in self.down:
            x = res2(res1(x, cond), cond)
            skips.append(x)
            x = down(x)
        for res in self.mid:
            x = res(x, cond)
        for res1, res2, up in self.up:
            x = torch.cat([x, skips.pop()], dim=1)
            x = up(res2(res1(x, cond), cond))
        return self.final(x).transpose(1, 2)
