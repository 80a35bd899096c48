import json

import numpy as np
import pytest
import torch

from scp_wbc.cli import main
from scp_wbc.policy.checkpoint import CheckpointError, load_checkpoint
from scp_wbc.policy.config import apply_overrides
from scp_wbc.policy.train import train


def test_train_checkpoint_plot_and_exact_resume(tiny_data, tiny_config, tmp_path):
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
    a, b = load_checkpoint(tmp_path / "full.pt"), load_checkpoint(tmp_path / "part.pt")
    for k, v in a.ema_policy.state_dict().items():
        torch.testing.assert_close(b.ema_policy.state_dict()[k], v, rtol=1e-5, atol=1e-6)
    # extending a finished run continues from its last step
    longer = train(tiny_data, apply_overrides(cfg, ["train.steps=7"]), tmp_path / "part.pt", seed=1, resume=True,
                   progress=False)
    assert len(longer.losses) == 7 and longer.losses[:6] == resumed.losses
    with pytest.raises(CheckpointError, match="seed"):
        train(tiny_data, cfg, tmp_path / "part.pt", seed=2, resume=True, progress=False)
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
