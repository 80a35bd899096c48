"""Closed-loop real-time factor per method (simulated s per wall s, cameras rendered) and time per stage.

Uses the committed checkpoint of the task (``checkpoints/<task>-<robot>.pt``) or ``--checkpoint``;
without one it records two short scripted demonstrations and trains the ``cpu`` policy for a few
steps (same network, so the same inference cost; its motion is not meaningful). Figures:
``rtf_<method>`` (sim s / wall s), ``stage_<method>_<stage>`` (mean ms per call) and
``policy_latency_<method>`` (mean ms per inference).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

BENCH = "loop"


def add_arguments(p: Any) -> None:
    p.add_argument("--task", default="whiteboard", help="task (default whiteboard)")
    p.add_argument("--robot", default="iiwa14", help="robot (default iiwa14)")
    p.add_argument("--methods", nargs="+", default=["scp", "dp", "mdp", "acp", "expert"], help="methods to time")
    p.add_argument("--checkpoint", default=None, help="policy checkpoint (default: the committed one)")
    p.add_argument("--duration", type=float, default=4.0, help="simulated seconds per method (default 4)")


def _tiny_checkpoint(task: Any, robot: Any, folder: Path) -> Path:
    from scp_wbc.data.replay_buffer import ReplayBuffer, demos_schema
    from scp_wbc.expert.episode import EpisodeConfig, ExpertMethod, run_episode
    from scp_wbc.methods.demo_prior import fit_demo_prior
    from scp_wbc.policy.config import apply_overrides, preset
    from scp_wbc.policy.train import train

    cfg = preset("cpu")
    cams = list(cfg.encoder.cameras)
    size = tuple(task.cameras.size)
    data = folder / "demos.zarr"
    attrs = {"task": task.name, "robot": robot.name, "camera_names": list(task.cameras.names),
             "image_size": list(size), "low_dim_hz": 120, "image_hz": 10}
    rb = ReplayBuffer.create(data, attrs, demos_schema(robot.n, list(task.cameras.names), size))
    for seed in range(2):
        r = run_episode(task, robot, ExpertMethod(), seed=seed, config=EpisodeConfig(time_budget=5.0))
        rb.append_episode(r.low_dim, r.images, r.obs_time, r.obs_index, meta={"seed": seed})
    cfg = apply_overrides(cfg, ["train.steps=10", "train.batch_size=8", "train.val_fraction=0.0",
                                "train.val_every=1000", "train.ckpt_every=1000", "train.warmup_steps=2"])
    ckpt = folder / "bench.pt"
    train(data, cfg, ckpt, seed=0, progress=False)
    fit_demo_prior(data).save(ckpt.with_suffix(""))
    assert all(c in task.cameras.names for c in cams)
    return ckpt


def run(args: Any) -> list[dict[str, Any]]:
    import torch

    from scp_wbc.bench import figure
    from scp_wbc.eval.episode import default_checkpoint, load_setup, run_trial
    from scp_wbc.eval.runner import LoopConfig
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.task import load_task

    torch.set_num_threads(2)
    task = load_task(args.task)
    robot = load_robot(args.robot)
    ckpt = Path(args.checkpoint) if args.checkpoint else default_checkpoint(args.task, args.robot)
    tmp = None
    trained = "committed"
    if any(m != "expert" for m in args.methods) and not ckpt.is_file():
        tmp = tempfile.TemporaryDirectory(prefix="scp-wbc-bench-")
        ckpt = _tiny_checkpoint(task, robot, Path(tmp.name))
        trained = "tiny (10 steps)"
    out = []
    try:
        for m in args.methods:
            setup = load_setup(task, robot, m, checkpoint=ckpt if m != "expert" else None)
            loop = LoopConfig(time_budget=args.duration, stop_on_unsafe=False, stop_when_clean=False)
            _, res = run_trial(setup, seed=0, loop=loop)
            extra = {"task": task.name, "robot": robot.name, "method": m, "checkpoint": trained if m != "expert" else None}
            out.append(figure(BENCH, f"rtf_{m}", res.rtf, "sim_s/wall_s", **extra))
            for stage, s in sorted(res.timing.items()):
                out.append(figure(BENCH, f"stage_{m}_{stage}", s["mean_ms"], "ms", calls=s["calls"], **extra))
            if "policy" in res.timing:
                out.append(figure(BENCH, f"policy_latency_{m}", res.timing["policy"]["mean_ms"], "ms", **extra))
    finally:
        if tmp is not None:
            tmp.cleanup()
    return out
