"""Shared helpers for the policy tests: one thread, a tiny synthetic dataset (the tiny config is in tests/conftest.py)."""

from __future__ import annotations

import os

import pytest
import torch

from scp_wbc.data.synthetic import write_synthetic_dataset

os.environ.setdefault("OMP_NUM_THREADS", "1")
torch.set_num_threads(1)


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """Path of a 3-episode synthetic buffer with 16x16 images (2 s episodes, 20 images each)."""
    path = tmp_path_factory.mktemp("policy") / "tiny.zarr"
    write_synthetic_dataset(path, 3, seed=5, image_size=(16, 16), duration=2.0)
    return path
