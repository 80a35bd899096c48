"""Closed-loop real-time factor per method (simulated s per wall s, cameras rendered) and time per stage.

Uses the committed checkpoint of the task (``checkpoints/<task>-<robot>.pt``) or ``--checkpoint``;
without one it records two short scripted demonstrations and trains the ``cpu`` policy for a few
steps (same network, so the same inference cost; its motion is not meaningful). Figures:
``rtf_<method>`` (sim s / wall s), ``stage_<method>_<stage>`` (mean ms per call) and
``policy_latency_<method>`` (mean ms per inference). ``--inference-steps`` and ``--action-horizon``
apply to the learned methods timed (the runner's T_a = 8 and the checkpoint's DDIM steps by
default); every figure of a learned method records the values it ran with.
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
    p.add_argument("--inference-steps", type=int, default=None, metavar="N",
                   help="DDIM steps per inference of the learned methods (default: the checkpoint's)")
    p.add_argument("--action-horizon", type=int, default=None, metavar="N",
                   help="policy steps executed per inference (T_a) by the learned methods (default 8)")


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
    from scp_wbc.config import ConfigError
    from scp_wbc.eval.episode import default_checkpoint, load_setup, run_trial
    from scp_wbc.eval.runner import LoopConfig
    from scp_wbc.methods.registry import LEARNED
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.task import load_task

    asked = args.inference_steps is not None or args.action_horizon is not None
    if asked and not any(m in LEARNED for m in args.methods):
        raise ConfigError(f"--inference-steps / --action-horizon: none of {', '.join(args.methods)} runs a policy "
                          f"(only {', '.join(LEARNED)} do)")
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
            learned = m in LEARNED
            setup = load_setup(task, robot, m, checkpoint=ckpt if learned else None,
                               inference_steps=args.inference_steps if learned else None,
                               action_horizon=args.action_horizon if learned else None)
            horizon = setup.action_horizon or LoopConfig.action_horizon
            loop = LoopConfig(time_budget=args.duration, stop_on_unsafe=False, stop_when_clean=False,
                              action_horizon=horizon)
            _, res = run_trial(setup, seed=0, loop=loop)
            extra: dict[str, Any] = {"task": task.name, "robot": robot.name, "method": m,
                                     "checkpoint": trained if learned else None}
            if learned:
                extra.update(inference_steps=setup.policy.cfg.diffusion.inference_steps,  # set_inference_steps keeps it
                             action_horizon=horizon)
            out.append(figure(BENCH, f"rtf_{m}", res.rtf, "sim_s/wall_s", **extra))
            for stage, s in sorted(res.timing.items()):
                out.append(figure(BENCH, f"stage_{m}_{stage}", s["mean_ms"], "ms", calls=s["calls"], **extra))
            if "policy" in res.timing:
                out.append(figure(BENCH, f"policy_latency_{m}", res.timing["policy"]["mean_ms"], "ms", **extra))
    finally:
        if tmp is not None:
            tmp.cleanup()
    return out
