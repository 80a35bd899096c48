import json
import logging

import numpy as np
import pytest
import torch

from scp_wbc.cli import main
from scp_wbc.policy.checkpoint import CheckpointError, load_checkpoint
from scp_wbc.policy.config import apply_overrides
from scp_wbc.policy.train import train


def test_train_checkpoint_plot_and_exact_resume(tiny_data, tiny_config, tmp_path, caplog):
    cfg = tiny_config("train.steps=6", "train.ckpt_every=3", "train.val_every=3")
    full = train(tiny_data, cfg, tmp_path / "full.pt", seed=1, progress=False)
    assert len(full.losses) == 6 and all(np.isfinite(full.losses))
    assert [s for s, _ in full.val_losses] == [3, 6]
    assert (tmp_path / "full.pt.loss.png").stat().st_size > 1000
    log = json.loads((tmp_path / "full.pt.log.json").read_text())
    assert set(log["open_loop"]) >= {"pos_err_mm", "hold_err_mm", "spread_mm"}
    ck = load_checkpoint(tmp_path / "full.pt")
    assert ck.step == 6 and ck.seed == 1 and ck.ema_policy is not None and ck.optimizer is not None
    from scp_wbc.data import ReplayBuffer

    assert ck.dataset_fingerprint == ReplayBuffer.open(tiny_data).fingerprint()
    # interrupted after 3 steps, then resumed to 6: same trajectory
    part = train(tiny_data, cfg, tmp_path / "part.pt", seed=1, progress=False, stop_at=3)
    assert part.losses == pytest.approx(full.losses[:3], rel=1e-6)
    assert load_checkpoint(tmp_path / "part.pt").step == 3
    resumed = train(tiny_data, cfg, tmp_path / "part.pt", seed=1, resume=True, progress=False)
    assert resumed.losses == pytest.approx(full.losses, rel=1e-5)
    n = torch.get_num_threads()
    assert load_checkpoint(tmp_path / "full.pt").extra["history"]["threads"] == [[0, n]]
    assert load_checkpoint(tmp_path / "part.pt").extra["history"]["threads"] == [[0, n], [3, n]]
    a, b = load_checkpoint(tmp_path / "full.pt"), load_checkpoint(tmp_path / "part.pt")
    for k, v in a.ema_policy.state_dict().items():
        torch.testing.assert_close(b.ema_policy.state_dict()[k], v, rtol=1e-5, atol=1e-6)
    # extending a finished run continues from its last step; on another thread count it says so
    other = 1 if n > 1 else 2
    torch.set_num_threads(other)
    try:
        with caplog.at_level(logging.WARNING, logger="scp_wbc.policy.train"):
            longer = train(tiny_data, apply_overrides(cfg, ["train.steps=7"]), tmp_path / "part.pt", seed=1,
                           resume=True, progress=False)
    finally:
        torch.set_num_threads(n)
    assert len(longer.losses) == 7 and longer.losses[:6] == resumed.losses
    assert f"resumed on {other} torch threads, earlier steps ran on [{n}]" in caplog.text
    assert load_checkpoint(tmp_path / "part.pt").extra["history"]["threads"][-1] == [6, other]
    with pytest.raises(CheckpointError, match="seed"):
        train(tiny_data, cfg, tmp_path / "part.pt", seed=2, resume=True, progress=False)
    # a schedule shorter than the checkpoint's step is refused, and the checkpoint is left as it was
    before = (tmp_path / "part.pt").read_bytes()
    with pytest.raises(CheckpointError, match="at step 7, past train.steps 5"):
        train(tiny_data, apply_overrides(cfg, ["train.steps=5"]), tmp_path / "part.pt", seed=1, resume=True,
              progress=False)
    assert (tmp_path / "part.pt").read_bytes() == before
    assert load_checkpoint(tmp_path / "part.pt").step == 7
    with pytest.raises(CheckpointError, match="denoiser.type"):
        train(tiny_data, apply_overrides(cfg, ["denoiser.type=transformer"]), tmp_path / "part.pt", seed=1,
              resume=True, progress=False)


def test_cli_train(tiny_data, tiny_overrides, tmp_path, capsys):
    args = ["train", "--data", str(tiny_data), "--config", "cpu", "--out", str(tmp_path / "cli.pt"), "--steps", "2",
            "--seed", "4", "--no-progress"]
    for o in tiny_overrides:
        args += ["--override", o]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "open-loop position error" in out and "checkpoint" in out
    assert load_checkpoint(tmp_path / "cli.pt").step == 2
    assert main(["train", "--data", str(tiny_data), "--out", str(tmp_path / "x.pt"), "--override", "train.nope=1"]) == 2
    assert "train.nope" in capsys.readouterr().err


def test_fine_tune_starts_from_the_deployed_weights_of_another_dataset(tiny_data, tiny_config, tmp_path):
    from scp_wbc.data.synthetic import write_synthetic_dataset
    from scp_wbc.policy.export import export_checkpoint

    cfg = tiny_config("train.steps=4", "train.ckpt_every=4", "train.val_every=4")
    base = train(tiny_data, cfg, tmp_path / "base.pt", seed=1, progress=False)
    export_checkpoint(base.checkpoint, tmp_path / "deploy.pt")
    other = write_synthetic_dataset(tmp_path / "other.zarr", 3, seed=9, image_size=(16, 16), duration=2.0)
    deployed = load_checkpoint(tmp_path / "deploy.pt").deployed().state_dict()
    # zero steps of fine-tuning: the new checkpoint's weights and EMA are the deployed ones exactly
    ft = train(other.path, apply_overrides(cfg, ["train.lr=0.0005"]), tmp_path / "ft0.pt", seed=1, progress=False,
               init_from=tmp_path / "deploy.pt", stop_at=0)
    ck = load_checkpoint(ft.checkpoint)
    for k, v in deployed.items():
        torch.testing.assert_close(ck.policy.state_dict()[k], v)
        torch.testing.assert_close(ck.ema_policy.state_dict()[k], v)
    init = ck.extra["history"]["init_from"]
    assert init["step"] == 4 and init["dataset_fingerprint"] == load_checkpoint(tmp_path / "deploy.pt").dataset_fingerprint
    assert ck.dataset_fingerprint == other.fingerprint() != init["dataset_fingerprint"]
    # a run from scratch on the same data and seed differs from the fine-tuned one
    ft2 = train(other.path, cfg, tmp_path / "ft.pt", seed=1, progress=False, init_from=tmp_path / "deploy.pt")
    scratch = train(other.path, cfg, tmp_path / "scratch.pt", seed=1, progress=False)
    assert len(ft2.losses) == 4 and ft2.losses != pytest.approx(scratch.losses, rel=1e-3)
    # augmentation may change in a fine-tune (the network is the same); an incompatible source is refused
    noisy = train(other.path, apply_overrides(cfg, ["train.proprio_noise=0.1"]), tmp_path / "noisy.pt", seed=1,
                  progress=False, init_from=tmp_path / "deploy.pt")
    assert load_checkpoint(noisy.checkpoint).config.train.proprio_noise == 0.1
    tilted = train(other.path, apply_overrides(cfg, ["train.tilt_noise_deg=2.0"]), tmp_path / "tilted.pt", seed=1,
                   progress=False, init_from=tmp_path / "deploy.pt")
    assert load_checkpoint(tilted.checkpoint).config.train.tilt_noise_deg == 2.0
    assert tilted.losses != pytest.approx(ft2.losses, rel=1e-3)
    assert noisy.losses != pytest.approx(ft2.losses, rel=1e-3)
    with pytest.raises(CheckpointError, match="denoiser.type"):
        train(other.path, apply_overrides(cfg, ["denoiser.type=transformer"]), tmp_path / "bad.pt", seed=1,
              progress=False, init_from=tmp_path / "deploy.pt")


def test_proprio_min_range_floors_the_fitted_proprio_normaliser(tiny_data, tiny_config, tmp_path):
    """Only the named key's columns change; they span at least the floor; a fine-tune may not change it."""
    plain = train(tiny_data, tiny_config("train.steps=1"), tmp_path / "a.pt", progress=False)
    floored = train(tiny_data, tiny_config("train.steps=1", "encoder.proprio_min_range={tool_rot6d: 4.0}"),
                    tmp_path / "b.pt", progress=False)
    a, b = (load_checkpoint(r.checkpoint).deployed().normalizer.scale("proprio").numpy() for r in (plain, floored))
    sm = load_checkpoint(floored.checkpoint).shape_meta
    rot = np.zeros(len(a), bool)
    rot[sm.proprio_slice("tool_rot6d")] = True
    assert np.all(b[rot] <= 2.0 / 4.0 + 1e-6) and np.any(a[rot] > 2.0 / 4.0 + 1e-3)
    np.testing.assert_array_equal(a[~rot], b[~rot])
    with pytest.raises(CheckpointError, match="proprio_min_range"):
        train(tiny_data, tiny_config("train.steps=1"), tmp_path / "c.pt", progress=False, init_from=floored.checkpoint)
