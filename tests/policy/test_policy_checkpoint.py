import numpy as np
import pytest
import torch

from scp_wbc.policy.checkpoint import CheckpointError, load_checkpoint, load_policy, save_checkpoint
from scp_wbc.policy.dataset import SequenceDataset
from scp_wbc.policy.diffusion import DiffusionPolicy
from scp_wbc.policy.ema import EMA


def _obs(ds):
    b = ds.get_batch([4])
    return {"images": {c: v[0].permute(0, 2, 3, 1).numpy() for c, v in b["images"].items()},
            "tool_pos": b["proprio"][0, :, :3].numpy(),
            "tool_quat": np.tile([0.0, 1.0, 0.0, 0.0], (2, 1)),
            "joint_pos": b["proprio"][0, :, 9:16].numpy()}


def test_round_trip_exact(tiny_data, tiny_config, tmp_path):
    cfg = tiny_config()
    ds = SequenceDataset(tiny_data, cfg)
    torch.manual_seed(0)
    pol = DiffusionPolicy(cfg, ds.shape_meta)
    pol.normalizer.fit(ds.normalizer_data())
    ema = EMA(pol)
    with torch.no_grad():
        for p in ema.model.parameters():
            p.add_(0.01)
    path = save_checkpoint(tmp_path / "a.pt", pol, ema_policy=ema.model, ema_step_count=7, step=12, seed=3,
                           dataset_fingerprint=ds.fingerprint)
    ck = load_checkpoint(path, expected_config=cfg)
    assert ck.step == 12 and ck.seed == 3 and ck.ema_step_count == 7 and ck.dataset_fingerprint == ds.fingerprint
    assert ck.version and ck.shape_meta == ds.shape_meta
    for k, v in pol.state_dict().items():
        assert torch.equal(ck.policy.state_dict()[k], v), k
    obs = _obs(ds)
    np.testing.assert_array_equal(pol.predict(obs, seed=5).positions, ck.policy.predict(obs, seed=5).positions)
    np.testing.assert_array_equal(ema.model.predict(obs, seed=5).quats, load_policy(path).predict(obs, seed=5).quats)
    assert not np.array_equal(pol.predict(obs, seed=5).positions, load_policy(path).predict(obs, seed=5).positions)


def test_corrupt_and_foreign_files(tiny_data, tiny_config, tmp_path):
    cfg = tiny_config()
    ds = SequenceDataset(tiny_data, cfg)
    pol = DiffusionPolicy(cfg, ds.shape_meta)
    path = save_checkpoint(tmp_path / "a.pt", pol)
    raw = path.read_bytes()
    (tmp_path / "trunc.pt").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(tmp_path / "trunc.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(tmp_path / "junk.pt")
    torch.save({"state_dict": {}}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not an scp-wbc policy checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")
    other = tiny_config("denoiser.type=transformer")
    with pytest.raises(CheckpointError, match="denoiser.type"):
        load_checkpoint(path, expected_config=other)
    # weights that do not fit the stored config
    state = torch.load(path, weights_only=True)
    state["config"]["denoiser"]["down_dims"] = [8, 16]
    torch.save(state, tmp_path / "mismatch.pt")
    with pytest.raises(CheckpointError, match="weights do not match"):
        load_checkpoint(tmp_path / "mismatch.pt")
