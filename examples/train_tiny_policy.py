"""Train a tiny diffusion policy in about a minute on the CPU, then ask it for intents.

Without --data this writes a small synthetic demonstration buffer (the same zarr layout that
``scp-wbc demos`` produces: tool poses, joints, forces, two 32x32 cameras), trains a shrunk
version of the ``cpu`` preset for a few hundred steps, reloads the checkpoint and predicts the
next 16 tool poses (the policy's *intents*) from the first observations of an episode,
printing them beside the demonstrated ones.

    .venv/bin/python examples/train_tiny_policy.py --steps 200 --out /tmp/tiny_policy.pt
    .venv/bin/python examples/train_tiny_policy.py --data demos/whiteboard.zarr   # your demos
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import torch

from scp_wbc.data.replay_buffer import ReplayBuffer
from scp_wbc.data.synthetic import write_synthetic_dataset
from scp_wbc.policy.checkpoint import load_policy
from scp_wbc.policy.config import apply_overrides, preset
from scp_wbc.policy.train import train

#: A small network: narrow ResNet, few keypoints, a two-level 1-D U-Net.
TINY = ["encoder.image_size=[32,32]", "encoder.crop=[28,28]", "encoder.width=8", "encoder.feature_dim=16",
        "encoder.num_keypoints=8", "encoder.proprio_hidden=32", "encoder.proprio_dim=16",
        "denoiser.down_dims=[32,64]", "denoiser.step_embed_dim=16", "train.batch_size=16",
        "train.warmup_steps=20", "train.val_every=100", "train.val_batches=1", "train.ckpt_every=100",
        "train.lr=1e-3"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=None, help="replay buffer (default: synthetic demos)")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--out", type=Path, default=Path("tiny_policy.pt"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)

    data = args.data
    tmp = None
    overrides = list(TINY)
    if data is None:
        tmp = tempfile.TemporaryDirectory()
        data = Path(tmp.name) / "synthetic.zarr"
        write_synthetic_dataset(data, n_episodes=6, seed=args.seed, image_size=(32, 32), duration=4.0,
                                camera_names=tuple(preset("cpu").encoder.cameras))
        print(f"wrote 6 synthetic demonstrations to {data}")
    else:  # train on the buffer's own image size and cameras
        rb = ReplayBuffer.open(data, "r")
        h, w = rb.attrs["image_size"]
        overrides = [o for o in overrides if not o.startswith(("encoder.image_size", "encoder.crop"))]
        overrides += [f"encoder.image_size=[{h},{w}]", f"encoder.crop=[{int(h * 0.9)},{int(w * 0.9)}]",
                      f"encoder.cameras={list(rb.camera_names)[:2]}".replace("'", '"')]
    cfg = apply_overrides(preset("cpu"), [*overrides, f"train.steps={args.steps}"])
    res = train(data, cfg, args.out, seed=args.seed, device="cpu", progress=True)
    first, last = np.mean(res.losses[:10]), np.mean(res.losses[-10:])
    print(f"{res.steps} steps at {res.steps_per_s:.1f} steps/s: loss {first:.3f} -> {last:.3f}; checkpoint {res.checkpoint}")
    if res.open_loop:
        print(f"open-loop position error {res.open_loop['pos_err_mm']:.1f} mm "
              f"(holding still would give {res.open_loop['hold_err_mm']:.1f} mm)")

    policy = load_policy(args.out)
    ep = ReplayBuffer.open(data, "r").get_episode(0)
    k = 5  # the 6th image of the episode, with the one before it as history
    idx = ep.obs_index[k - 1:k + 1]
    obs = {"images": {c: ep.images[c][k - 1:k + 1] for c in policy.cfg.encoder.cameras},
           "tool_pos": ep.low_dim["tool_pos"][idx], "tool_quat": ep.low_dim["tool_quat"][idx],
           "joint_pos": ep.low_dim["joint_pos"][idx], "force_est": ep.low_dim["force_est"][idx]}
    intents = policy.predict(obs, seed=0)
    demo = ep.low_dim["tool_pos"][ep.obs_index[k + 1:k + 1 + len(intents.positions)]]
    print(f"intents ({len(intents.positions)} poses at {1 / intents.dt:.0f} Hz, {intents.latency_ms:.0f} ms):")
    print("   i   predicted xyz (m)           demonstrated xyz (m)")
    for i in range(0, min(len(demo), len(intents.positions)), 3):
        print(f"  {i:2d}   {np.round(intents.positions[i], 3)!s:<26}  {np.round(demo[i], 3)}")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
