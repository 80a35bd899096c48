"""Data-parallel training (gloo, 2 CPU processes) follows the single-process trajectory."""

import json

import numpy as np
import torch.multiprocessing as mp

from scp_wbc.policy.train import distributed_worker, train


def test_two_processes_match_one(tiny_data, tiny_config, tmp_path):
    cfg = tiny_config("train.steps=3", "train.batch_size=8", "train.val_every=100", "train.ckpt_every=100")
    single = train(tiny_data, cfg, tmp_path / "single.pt", seed=2, progress=False)
    result = tmp_path / "ddp.json"
    mp.spawn(distributed_worker, nprocs=2, join=True,
             args=(2, str(tmp_path / "init"), str(tiny_data), cfg.to_dict(), str(tmp_path / "ddp.pt"), 2, str(result)))
    ddp = json.loads(result.read_text())["losses"]
    assert len(ddp) == 3
    np.testing.assert_allclose(ddp, single.losses, rtol=1e-4)
    assert len(set(np.round(single.losses, 6))) == 3  # a real trajectory, not a constant
