"""Transformer noise predictor (paper Section II-C).

Every position of the noisy action sequence is a token; the diffusion step k and the T_o
observation features (mapped by a shared MLP) are embedded as memory tokens that the action
tokens attend to in ``torch.nn.TransformerDecoder`` blocks (self-attention over action
tokens, cross-attention to [step token, observation tokens]).
"""

from __future__ import annotations

import torch
from torch import nn

from scp_wbc.policy.unet1d import SinusoidalStepEmbedding


class TransformerDenoiser(nn.Module):
    """eps(A^k, k, obs): (B, T, A), (B,), (B, T_o, D) -> (B, T, A)."""

    def __init__(self, action_dim: int, obs_dim: int, horizon: int, obs_horizon: int,
                 n_emb: int = 256, n_head: int = 4, n_layer: int = 8, p_drop: float = 0.0):
        super().__init__()
        self.action_in = nn.Linear(action_dim, n_emb)
        self.action_pos = nn.Parameter(torch.zeros(1, horizon, n_emb))
        self.step_emb = nn.Sequential(SinusoidalStepEmbedding(n_emb), nn.Linear(n_emb, n_emb), nn.Mish(),
                                      nn.Linear(n_emb, n_emb))
        self.obs_mlp = nn.Sequential(nn.Linear(obs_dim, n_emb), nn.Mish(), nn.Linear(n_emb, n_emb))
        self.cond_pos = nn.Parameter(torch.zeros(1, 1 + obs_horizon, n_emb))
        layer = nn.TransformerDecoderLayer(n_emb, n_head, 4 * n_emb, p_drop, activation="gelu",
                                           batch_first=True, norm_first=True)
        self.decoder = nn.TransformerDecoder(layer, n_layer)
        self.norm = nn.LayerNorm(n_emb)
        self.head = nn.Linear(n_emb, action_dim)
        nn.init.normal_(self.action_pos, std=0.02)
        nn.init.normal_(self.cond_pos, std=0.02)

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor, obs_tokens: torch.Tensor) -> torch.Tensor:
        x = self.action_in(sample) + self.action_pos[:, : sample.shape[1]]
        memory = torch.cat([self.step_emb(timestep).unsqueeze(1), self.obs_mlp(obs_tokens)], dim=1)
        memory = memory + self.cond_pos[:, : memory.shape[1]]
        return self.head(self.norm(self.decoder(x, memory)))
