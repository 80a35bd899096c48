"""Exponential moving average of model weights with warm-up (Diffusion-Policy style).

decay(step) = clip(1 - (1 + step / inv_gamma) ** -power, min_decay, max_decay), 0 for the first
``update_after_step`` steps (the average then just copies the weights).
"""

from __future__ import annotations

import copy

import torch
from torch import nn


class EMA:
    """Keeps ``self.model``, an averaged copy of the trained model (kept in eval mode)."""

    def __init__(self, model: nn.Module, power: float = 0.75, max_decay: float = 0.9999,
                 min_decay: float = 0.0, inv_gamma: float = 1.0, update_after_step: int = 0):
        self.model = copy.deepcopy(model).eval().requires_grad_(False)
        self.power, self.max_decay, self.min_decay = power, max_decay, min_decay
        self.inv_gamma, self.update_after_step = inv_gamma, update_after_step
        self.step_count = 0
        self.decay = 0.0

    def get_decay(self, step: int) -> float:
        """Decay used at optimisation step ``step`` (0-based count of updates)."""
        s = step - self.update_after_step - 1
        if s <= 0:
            return 0.0
        d = 1.0 - (1.0 + s / self.inv_gamma) ** -self.power
        return float(min(max(d, self.min_decay), self.max_decay))

    @torch.no_grad()
    def step(self, model: nn.Module) -> None:
        """Blend the current weights of ``model`` into the average (buffers are copied)."""
        self.decay = self.get_decay(self.step_count)
        src = dict(model.named_parameters())
        for name, p in self.model.named_parameters():
            q = src[name].detach()
            if self.decay == 0.0:
                p.copy_(q)
            else:
                p.mul_(self.decay).add_(q, alpha=1.0 - self.decay)
        bsrc = dict(model.named_buffers())
        for name, b in self.model.named_buffers():
            b.copy_(bsrc[name])
        self.step_count += 1

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "step_count": self.step_count}

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.step_count = int(state["step_count"])
