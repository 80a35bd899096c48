"""``scp-wbc eval --task T --robot R --method M --groups G --trials K --out DIR``."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

from scp_wbc.config import int_arg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval", help="evaluate a method in groups of trials and write results.json",
        description="Run G groups (one fixed stain layout each) of K trials of a method on a task and write "
                    "DIR/results.json (success_mean/std over groups, AWT over successful trials, SAE, peak "
                    "acceleration, unsafe events, seed, config, version) and DIR/trials.jsonl (one line per "
                    "trial). --task and --robot take a name or a YAML path.")
    p.add_argument("--task", required=True, help="task name in tasks/ or task YAML path")
    p.add_argument("--robot", default="iiwa14", help="robot name, robot YAML or URDF (default iiwa14)")
    p.add_argument("--ee-frame", default=None, help="flange frame (for a bare URDF robot)")
    p.add_argument("--method", default="expert", help="method name (default expert)")
    p.add_argument("--groups", type=int_arg, default=5, help="groups with a fixed stain layout (default 5)")
    p.add_argument("--trials", type=int_arg, default=20, help="trials per group (default 20)")
    p.add_argument("--seed", type=int_arg, default=0, help="evaluation seed (default 0)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--save-logs", action="store_true", help="also save every trial's run log (DIR/logs/*.npz)")
    p.add_argument("--time-budget", type=float, default=None, help="episode time budget s (default: the task's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_eval)


def _name(arg: str) -> str:
    return Path(arg).stem if (arg.endswith((".yaml", ".yml", ".urdf")) or "/" in arg) else arg


def results_record(task_arg: str, robot_arg: str, method: str, summary: dict[str, Any], seed: int,
                   config: dict[str, Any]) -> dict[str, Any]:
    """One results.json record (layout of the design notes, section 5)."""
    from scp_wbc import __version__

    rec = {"task": _name(task_arg), "robot": _name(robot_arg), "method": method}
    rec.update({k: summary.get(k) for k in ("success_mean", "success_std", "awt", "sae_pos_mm", "sae_ori_deg",
                                           "peak_acc", "unsafe_events", "trials")})
    rec.update({k: summary.get(k) for k in ("groups", "peak_acc_median", "contact_loss", "curvature_mean", "peak_force",
                                           "clean_time")})
    rec.update({k: summary.get(k) for k in ("failures", "cells_left_median", "cleaned_fraction", "residue_unseen")})
    rec.update({"seed": int(seed), "config": config, "version": __version__})
    return rec


def _eval(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from scp_wbc.control.config import CONTROLLER_DEFAULTS
    from scp_wbc.expert.episode import EpisodeConfig
    from scp_wbc.eval.trials import EVAL_METHODS, TrialsError, run_trials
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.task import load_task

    if args.method not in EVAL_METHODS:
        raise TrialsError(f"unknown method {args.method!r} for eval; known: {', '.join(sorted(EVAL_METHODS))}")
    if args.groups < 1 or args.trials < 1:
        raise TrialsError(f"--groups and --trials must be >= 1 (got {args.groups}, {args.trials})")
    task = load_task(args.task)
    robot = load_robot(args.robot, ee_frame=args.ee_frame)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    factory = EVAL_METHODS[args.method]()
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=args.groups * args.trials, desc=f"eval {args.method} {task.name}/{robot.name}", unit="trial")
    lines = []

    def on_trial(g: int, k: int, m: Any) -> None:
        lines.append({"group": g, "trial": k, **m.to_json()})
        if bar is not None:
            bar.update(1)

    cfg = EpisodeConfig(images=False, time_budget=args.time_budget)
    try:
        res = run_trials(factory, task, robot, groups=args.groups, trials=args.trials, seed=args.seed,
                         episode_config=cfg, log_dir=(out / "logs") if args.save_logs else None, on_trial=on_trial)
    finally:
        if bar is not None:
            bar.close()
    config = {"groups": args.groups, "trials_per_group": args.trials, "task_file": str(task.source),
              "robot_file": str(args.robot), "time_budget": cfg.time_budget or task.episode.time_budget,
              "layouts": res.layouts, "controller_defaults": CONTROLLER_DEFAULTS}
    rec = results_record(args.task, args.robot, args.method, res.summary, args.seed, config)
    (out / "results.json").write_text(json.dumps([rec], indent=2, default=float))
    (out / "trials.jsonl").write_text("".join(json.dumps(l, default=float) + "\n" for l in lines))
    s = res.summary
    awt = "n/a" if s["awt"] is None else f"{s['awt']:.2f}"
    print(f"{rec['task']}/{rec['robot']}/{args.method}: success {s['success_mean']:.2f} +- {s['success_std']:.2f} "
          f"over {s['groups']} groups x {args.trials}, AWT {awt}, SAE {_f(s['sae_pos_mm'])} mm / "
          f"{_f(s['sae_ori_deg'])} deg, unsafe {s['unsafe_events']} -> {out / 'results.json'}")
    return 0


def _f(v: Any) -> str:
    return "n/a" if v is None else f"{v:.2f}"
