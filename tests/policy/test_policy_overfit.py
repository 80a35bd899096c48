"""A tiny policy memorises two synthetic episodes: open-loop position error below 2 mm."""

import numpy as np
import pytest

from scp_wbc.data.synthetic import write_synthetic_dataset
from scp_wbc.policy.checkpoint import load_checkpoint
from scp_wbc.policy.config import apply_overrides, preset
from scp_wbc.policy.dataset import SequenceDataset
from scp_wbc.policy.train import open_loop_errors, train


@pytest.mark.slow
def test_tiny_policy_overfits_two_episodes(tmp_path):
    data = tmp_path / "two.zarr"
    write_synthetic_dataset(data, 2, seed=3, image_size=(16, 16), duration=1.6, amplitude=0.4)
    cfg = apply_overrides(preset("cpu"), [
        "encoder.cameras=[wrist,front]", "encoder.image_size=[16,16]", "encoder.crop=[16,16]", "encoder.width=4",
        "encoder.feature_dim=8",
        "encoder.num_keypoints=4", "encoder.proprio_hidden=64", "encoder.proprio_dim=32",
        "denoiser.down_dims=[64,128]", "denoiser.step_embed_dim=32", "extra_channels=[]",
        "diffusion.prediction_type=sample", "train.steps=500", "train.batch_size=32", "train.lr=2e-3",
        "train.warmup_steps=20", "train.val_fraction=0.0", "train.val_every=100000", "train.ckpt_every=100000",
        "train.ema_max_decay=0.99"])
    res = train(data, cfg, tmp_path / "two.pt", seed=0, progress=False)
    assert np.mean(res.losses[-20:]) < 0.1 * np.mean(res.losses[:20])
    ds = SequenceDataset(data, cfg)
    err = open_loop_errors(load_checkpoint(tmp_path / "two.pt").policy, ds, n_samples=len(ds), seed=1)
    assert err["hold_err_mm"] > 20.0  # the targets really move
    assert err["pos_err_mm"] < 2.0, err
