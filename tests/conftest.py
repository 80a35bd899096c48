"""Fixtures shared by every test folder: the tiny policy config."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from scp_wbc.policy.config import PolicyConfig, apply_overrides, preset

# ``key=value`` overrides that turn the cpu preset into a policy small enough to train in seconds
# on the synthetic datasets (their cameras, 16x16 images).
TINY_POLICY = [
    "encoder.cameras=[wrist,front]",
    "encoder.image_size=[16,16]", "encoder.crop=[12,12]", "encoder.width=4", "encoder.feature_dim=8",
    "encoder.num_keypoints=4", "encoder.proprio_hidden=16", "encoder.proprio_dim=8",
    "denoiser.down_dims=[16,32]", "denoiser.step_embed_dim=8", "denoiser.n_emb=16", "denoiser.n_head=2",
    "denoiser.n_layer=1", "train.batch_size=8", "train.steps=4", "train.warmup_steps=2", "train.val_every=2",
    "train.val_batches=1", "train.ckpt_every=2",
]


@pytest.fixture
def tiny_overrides() -> list[str]:
    """The ``key=value`` overrides that turn the cpu preset into the tiny test config."""
    return list(TINY_POLICY)


@pytest.fixture
def tiny_config() -> Callable[..., PolicyConfig]:
    """Factory: the tiny cpu-derived config, with extra ``key=value`` overrides applied last."""
    def make(*overrides: str) -> PolicyConfig:
        return apply_overrides(preset("cpu"), [*TINY_POLICY, *overrides])
    return make
