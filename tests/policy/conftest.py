"""Shared helpers for the policy tests: tiny configs and tiny synthetic datasets."""

from __future__ import annotations

import os

import pytest
import torch

from scp_wbc.data.synthetic import write_synthetic_dataset
from scp_wbc.policy.config import PolicyConfig, apply_overrides, preset

os.environ.setdefault("OMP_NUM_THREADS", "1")
torch.set_num_threads(1)

TINY = [
    "encoder.cameras=[wrist,front]",  # the synthetic datasets' cameras
    "encoder.image_size=[16,16]", "encoder.crop=[12,12]", "encoder.width=4", "encoder.feature_dim=8",
    "encoder.num_keypoints=4", "encoder.proprio_hidden=16", "encoder.proprio_dim=8",
    "denoiser.down_dims=[16,32]", "denoiser.step_embed_dim=8", "denoiser.n_emb=16", "denoiser.n_head=2",
    "denoiser.n_layer=1", "train.batch_size=8", "train.steps=4", "train.warmup_steps=2", "train.val_every=2",
    "train.val_batches=1", "train.ckpt_every=2",
]


def _tiny_config(*overrides: str) -> PolicyConfig:
    return apply_overrides(preset("cpu"), [*TINY, *overrides])


@pytest.fixture
def tiny_config():
    """Factory: a very small cpu-derived config for fast tests, with extra ``key=value`` overrides."""
    return _tiny_config


@pytest.fixture
def tiny_overrides() -> list[str]:
    """The ``key=value`` overrides that turn the cpu preset into the tiny test config."""
    return list(TINY)


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """Path of a 3-episode synthetic buffer with 16x16 images (2 s episodes, 20 images each)."""
    path = tmp_path_factory.mktemp("policy") / "tiny.zarr"
    write_synthetic_dataset(path, 3, seed=5, image_size=(16, 16), duration=2.0)
    return path
