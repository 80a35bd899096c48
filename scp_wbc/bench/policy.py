"""Diffusion policy: inference latency (the preset's 16 DDIM steps or ``--inference-steps``), training
steps/s and parameter counts."""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from scp_wbc.bench import figure, time_calls

BENCH = "policy"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--configs", nargs="+", default=["cpu", "paper"], choices=["cpu", "paper"],
                        help="policy presets to measure (default: cpu paper)")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    parser.add_argument("--repeats", type=int, default=20, help="timed inference calls for the cpu config")
    parser.add_argument("--train-repeats", type=int, default=5, help="timed training steps for the cpu config")
    parser.add_argument("--inference-steps", type=int, default=None, metavar="N",
                        help="DDIM steps per timed inference (default: each preset's diffusion.inference_steps)")
    parser.add_argument("--paper-cpu-batch", type=int, default=2,
                        help="training batch for the paper config on CPU (the paper's 64 on CUDA)")


def _policy(name: str, device: torch.device):
    from scp_wbc.policy.config import preset
    from scp_wbc.policy.dataset import ShapeMeta
    from scp_wbc.policy.diffusion import DiffusionPolicy

    cfg = preset(name)
    sm = ShapeMeta(cameras=list(cfg.encoder.cameras), proprio_keys=list(cfg.encoder.proprio), n_joints=7, image_hz=10.0)
    torch.manual_seed(0)
    return cfg, DiffusionPolicy(cfg, sm).to(device)


def _obs(cfg, rng: np.random.Generator) -> dict:
    h, w = cfg.encoder.image_size
    to = cfg.obs_horizon
    return {"images": {c: rng.integers(0, 255, (to, h, w, 3), dtype=np.uint8) for c in cfg.encoder.cameras},
            "tool_pos": rng.normal(size=(to, 3)), "tool_quat": np.tile([0.0, 1.0, 0.0, 0.0], (to, 1)),
            "joint_pos": rng.normal(size=(to, 7)), "force_est": np.full(to, 5.0)}


def _batch(cfg, pol, b: int, rng: np.random.Generator) -> dict:
    h, w = cfg.encoder.image_size
    to, tp = cfg.obs_horizon, cfg.pred_horizon
    return {"images": {c: torch.from_numpy(rng.integers(0, 255, (b, to, 3, h, w), dtype=np.uint8))
                       for c in cfg.encoder.cameras},
            "proprio": torch.randn(b, to, pol.shape_meta.proprio_dim), "action": torch.randn(b, tp, cfg.action_dim)}


def run(args: argparse.Namespace) -> list[dict]:
    torch.set_num_threads(args.threads)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    rng = np.random.default_rng(0)
    out = []
    for name in args.configs:
        cfg, pol = _policy(name, device)
        out.append(figure(BENCH, "params", pol.num_parameters(), "count", config=name))
        enc = sum(p.numel() for p in pol.image_encoders.parameters())
        out.append(figure(BENCH, "params_image_encoders", enc, "count", config=name))
        pol.eval()
        if args.inference_steps is not None:
            pol.set_inference_steps(args.inference_steps)
        obs = _obs(cfg, rng)
        reps = args.repeats if (name == "cpu" or device.type == "cuda") else max(2, args.repeats // 10)
        lat = [pol.predict(obs, seed=i).latency_ms for i in range(2)]  # warm-up
        lat = [pol.predict(obs, seed=i).latency_ms for i in range(reps)]
        out.append(figure(BENCH, "infer_median", statistics.median(lat), "ms", config=name,
                          ddim_steps=cfg.diffusion.inference_steps, threads=args.threads, device=device.type))
        out.append(figure(BENCH, "infer_p90", float(np.percentile(lat, 90)), "ms", config=name))
        out.append(figure(BENCH, "infer_min", min(lat), "ms", config=name))
        pol.train()
        b = cfg.train.batch_size if (name == "cpu" or device.type == "cuda") else args.paper_cpu_batch
        opt = torch.optim.AdamW(pol.parameters(), lr=cfg.train.lr, weight_decay=cfg.train.weight_decay)
        batch = _batch(cfg, pol, b, rng)
        gen = torch.Generator().manual_seed(0)

        def step() -> None:
            loss = pol.compute_loss(batch, pol.training_randomness(b, gen))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if device.type == "cuda":
                torch.cuda.synchronize()

        treps = args.train_repeats if name == "cpu" or device.type == "cuda" else 1
        times = time_calls(step, treps, warmup=1)
        out.append(figure(BENCH, "train_steps_per_s", 1.0 / statistics.median(times), "1/s", config=name,
                          batch=b, threads=args.threads, device=device.type))
        del pol, opt
    return out


if __name__ == "__main__":  # pragma: no cover
    p = argparse.ArgumentParser()
    add_arguments(p)
    t0 = time.time()
    for f in run(p.parse_args()):
        print(f)
