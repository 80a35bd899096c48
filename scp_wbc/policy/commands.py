"""``scp-wbc train``: fit the diffusion policy on a demonstration replay buffer."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the diffusion policy on demonstrations",
                       description="Train the visuomotor diffusion policy (DDPM) on a zarr replay buffer. "
                                   "Under torchrun, one process per device trains data-parallel.")
    p.add_argument("--data", required=True, type=Path, help="replay buffer directory (zarr)")
    p.add_argument("--config", default="cpu", choices=["cpu", "paper"], help="policy preset (default: cpu)")
    p.add_argument("--out", required=True, type=Path, help="checkpoint file to write")
    p.add_argument("--steps", type=int, default=None, help="optimisation steps (default: the preset's)")
    p.add_argument("--resume", action="store_true", help="continue from --out if it exists")
    p.add_argument("--init-from", type=Path, default=None, metavar="CKPT",
                   help="fine-tune: start a new run from CKPT's weights (fresh optimiser and schedule; "
                        "CKPT may come from other demonstrations of the same task)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--override", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. denoiser.type=transformer (repeatable)")
    p.add_argument("--device", default=None, help="torch device (default: cuda when available, else cpu)")
    p.add_argument("--threads", type=int, default=None,
                   help="torch intra-op threads (default: torch's, one per core); use 1 when other jobs "
                        "share the CPU, or every op waits for a descheduled thread")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_train)


def _train(args: argparse.Namespace) -> int:
    import torch
    import torch.distributed as dist

    from scp_wbc.policy.config import apply_overrides, preset
    from scp_wbc.policy.train import init_distributed_from_env, train

    if args.threads is not None:
        if args.threads < 1:
            raise ValueError(f"--threads must be >= 1, got {args.threads}")
        torch.set_num_threads(args.threads)
    overrides = list(args.override)
    if args.steps is not None:
        overrides.append(f"train.steps={args.steps}")
    cfg = apply_overrides(preset(args.config), overrides)
    distributed = init_distributed_from_env()
    rank = dist.get_rank() if distributed else 0
    try:
        res = train(args.data, cfg, args.out, seed=args.seed, resume=args.resume, device=args.device,
                    progress=not args.no_progress, init_from=args.init_from)
    finally:
        if distributed and dist.is_initialized():
            dist.destroy_process_group()
    if rank == 0:
        ol = res.open_loop
        print(f"checkpoint: {res.checkpoint}")
        print(f"steps: {res.steps}  steps/s: {res.steps_per_s:.2f}  final loss: "
              f"{(sum(res.losses[-20:]) / max(1, len(res.losses[-20:]))):.4f}")
        if res.val_losses:
            print(f"validation loss (EMA): {res.val_losses[-1][1]:.4f}")
        if ol:
            print(f"open-loop position error: {ol['pos_err_mm']:.1f} mm (hold-position baseline "
                  f"{ol['hold_err_mm']:.1f} mm, target spread {ol['spread_mm']:.1f} mm, n={ol['n_samples']})")
            if "swap_images_err_mm" in ol:
                print(f"  with another sample's images: {ol['swap_images_err_mm']:.1f} mm, with another sample's "
                      f"proprioception: {ol['swap_proprio_err_mm']:.1f} mm")
            if "tilt_shift_mm" in ol:
                print(f"  the prediction moves {ol['tilt_shift_mm']:.1f} mm with the observed tool tilted "
                      f"{ol['tilt_deg']:g} deg")
        if res.plot:
            print(f"loss curve: {res.plot}")
    return 0
