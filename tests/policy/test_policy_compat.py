"""Backward compatibility: a tiny model with fixed seeds reproduces stored numbers.

If this fails after an intentional numerics change (architecture, initialisation, schedulers,
synthetic data), regenerate the fixture with
``.venv/bin/python tests/policy/test_policy_compat.py`` and say why in the change description.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

from scp_wbc.data.synthetic import write_synthetic_dataset
from scp_wbc.policy.config import apply_overrides, preset
from scp_wbc.policy.dataset import SequenceDataset
from scp_wbc.policy.diffusion import DiffusionPolicy

FIXTURE = Path(__file__).parent / "data" / "compat_v1.npz"
FROZEN = [
    "encoder.cameras=[wrist,front]",  # the synthetic datasets' cameras
    "encoder.image_size=[16,16]", "encoder.crop=[12,12]", "encoder.width=4", "encoder.feature_dim=8",
    "encoder.num_keypoints=4", "encoder.proprio_hidden=16", "encoder.proprio_dim=8",
    "denoiser.down_dims=[16,32]", "denoiser.step_embed_dim=8", "denoiser.kernel_size=5", "denoiser.n_groups=8",
    "diffusion.train_steps=100", "diffusion.inference_steps=16", "diffusion.beta_schedule=squaredcos_cap_v2",
    "diffusion.prediction_type=epsilon", "diffusion.clip_sample=true",
]


def compute(workdir: Path) -> dict[str, np.ndarray]:
    torch.set_num_threads(1)
    path = workdir / "compat.zarr"
    write_synthetic_dataset(path, 2, seed=5, image_size=(16, 16), duration=2.0)
    out = {}
    for denoiser in ("unet1d", "transformer"):
        cfg = apply_overrides(preset("cpu"), [*FROZEN, f"denoiser.type={denoiser}", "denoiser.n_emb=16",
                                              "denoiser.n_head=2", "denoiser.n_layer=1"])
        ds = SequenceDataset(path, cfg)
        torch.manual_seed(0)
        pol = DiffusionPolicy(cfg, ds.shape_meta)
        pol.normalizer.fit(ds.normalizer_data())
        gen = torch.Generator().manual_seed(0)
        with torch.no_grad():
            loss = pol.compute_loss(ds.get_batch(torch.arange(0, 40, 5)), pol.training_randomness(8, gen))
        b = ds.get_batch([7])
        obs = {"images": {c: v[0].permute(0, 2, 3, 1).numpy() for c, v in b["images"].items()},
               "tool_pos": b["proprio"][0, :, :3].numpy(), "tool_quat": np.tile([0.0, 1.0, 0.0, 0.0], (2, 1)),
               "joint_pos": b["proprio"][0, :, 9:16].numpy()}
        it = pol.predict(obs, seed=0)
        out[f"{denoiser}_loss"] = np.array(loss.item())
        out[f"{denoiser}_positions"] = it.positions
        out[f"{denoiser}_quats"] = it.quats
        out[f"{denoiser}_extras"] = np.concatenate([it.force[:, None], it.stiffness[:, None], it.vt_offset], axis=1)
    return out


def test_tiny_model_reproduces_stored_outputs(tmp_path):
    ref = np.load(FIXTURE)
    got = compute(tmp_path)
    assert sorted(ref.files) == sorted(got)
    for k in got:
        if k.endswith("_loss"):
            np.testing.assert_allclose(got[k], ref[k], rtol=1e-4, err_msg=k)
        elif k.endswith("_extras"):
            np.testing.assert_allclose(got[k], ref[k], rtol=1e-3, atol=1e-4, err_msg=k)
        else:
            np.testing.assert_allclose(got[k], ref[k], atol=1e-4, err_msg=k)


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as d:
        data = compute(Path(d))
    FIXTURE.parent.mkdir(parents=True, exist_ok=True)
    np.savez(FIXTURE, **data)
    print(f"wrote {FIXTURE}: " + ", ".join(f"{k}={v}" for k, v in data.items() if k.endswith("_loss")), file=sys.stderr)
