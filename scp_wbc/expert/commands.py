"""``scp-wbc demos --task T --robot R --episodes N --seed S --out PATH``."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from scp_wbc.config import int_arg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demos", help="record scripted-operator demonstrations into a zarr dataset",
        description="Run the scripted operator (the simulated teleoperator) on a task and write each "
                    "episode (120 Hz state, 10 Hz images of every camera, stain layout, success, wipe "
                    "count) to a zarr replay buffer. Writes are atomic per episode; running the same "
                    "command again resumes an interrupted dataset.")
    p.add_argument("--task", required=True, help="task name in tasks/ or task YAML path")
    p.add_argument("--robot", default="iiwa14", help="robot name, robot YAML or URDF (default iiwa14)")
    p.add_argument("--ee-frame", default=None, help="flange frame (for a bare URDF robot)")
    p.add_argument("--episodes", type=int_arg, default=200, help="episodes in the dataset (default 200, as the paper)")
    p.add_argument("--seed", type=int_arg, default=0, help="dataset seed (default 0)")
    p.add_argument("--out", required=True, help="dataset directory (zarr)")
    p.add_argument("--keep-failed", action="store_true", help="also store episodes that did not clean the surface")
    p.add_argument("--time-budget", type=float, default=None, help="episode time budget s (default: the task's)")
    p.add_argument("--workers", type=int_arg, default=1,
                   help="processes that record episodes at once (default 1); the dataset is the same, bit for "
                        "bit, as one process writes")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--controller-option", action="append", default=[], metavar="KEY=VALUE",
                   dest="controller_option",
                   help="override a key of the task's controller block, e.g. "
                        "force.friction_compensation=0 (the committed datasets were recorded with that and "
                        "normal_alignment.follow_reference=false, the free-form and windscreen ones also with "
                        "the Makefile's OLD_CONTROLLER; stored in the dataset's attributes; repeatable)")
    p.add_argument("--stain-option", action="append", default=[], metavar="KEY=VALUE", dest="stain_option",
                   help="override a key of the task's stains block, e.g. 'blob_radius=[0.005, 0.035]' "
                        "(scp_wbc.sim.stains.StainSpec; stored in the dataset's attributes; repeatable)")
    p.add_argument("--start-spread", type=float, default=0.0, metavar="FRACTION",
                   help="start this share of the episodes (0-1) with the tool above a point drawn over the "
                        "stain region instead of at the task's approach pose (default 0; "
                        "scp_wbc.expert.start; stored in the dataset's attributes)")
    p.add_argument("--start-height", type=float, nargs=2, default=[0.02, 0.12], metavar=("MIN", "MAX"),
                   help="height range of those starts above the surface, m (default 0.02 0.12)")
    p.set_defaults(func=_demos)
    m = sub.add_parser(
        "demos-merge", help="join demonstration datasets into one (to train a policy on them all)",
        description="Write the episodes of every DATASET, in order, to a new dataset at --out. The datasets "
                    "must share the schema, task, robot, cameras and rates; their other attributes (seed, "
                    "controller, stain and start options) are kept per source, and each episode's record "
                    "names its source. --out is complete or absent (written beside it, then moved); an --out "
                    "that already joins these datasets as they are now is left as it is.")
    m.add_argument("datasets", nargs="+", help="dataset directories (zarr), at least two")
    m.add_argument("--out", required=True,
                   help="dataset directory (zarr) to write; if it exists it must be a merge of exactly these datasets")
    m.set_defaults(func=_merge)


def _demos(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from scp_wbc.expert.demos import DemosError, generate_demos
    from scp_wbc.expert.episode import EpisodeConfig
    from scp_wbc.expert.start import StartSpread
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.task import load_task

    if args.episodes < 1:
        raise DemosError(f"--episodes must be >= 1 (got {args.episodes}); nothing to record")
    task = load_task(args.task)
    if args.controller_option:
        from scp_wbc.config import apply_overrides

        task.controller = apply_overrides(task.controller, list(args.controller_option), "--controller-option")
    if args.stain_option:
        from scp_wbc.config import apply_overrides

        task.stains = apply_overrides(task.stains, list(args.stain_option), "--stain-option")
    spread = StartSpread(fraction=float(args.start_spread), height=tuple(args.start_height))
    spread.validate()
    robot = load_robot(args.robot, ee_frame=args.ee_frame)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=args.episodes, desc=f"demos {task.name}/{robot.name}", unit="ep")

    def progress(n: int, total: int) -> None:
        if bar is not None:
            bar.n = n
            bar.refresh()

    cfg = EpisodeConfig(time_budget=args.time_budget)
    try:
        rep = generate_demos(task, robot, args.episodes, args.seed, args.out, keep_failed=args.keep_failed,
                             episode_config=cfg, progress=progress, controller_options=args.controller_option,
                             workers=args.workers, stain_options=args.stain_option, start_spread=spread)
    finally:
        if bar is not None:
            bar.close()
    print(f"{rep.path}: {rep.episodes} episodes ({rep.written} written now, {rep.attempts} attempts, "
          f"{rep.failed} unsuccessful) in {rep.seconds:.1f} s")
    return 0 if rep.episodes >= args.episodes else 1


def _merge(args: argparse.Namespace) -> int:
    from scp_wbc.data.merge import merge_datasets

    existed = Path(args.out).exists()
    rb = merge_datasets(args.datasets, args.out)
    counts = " + ".join(str(src["episodes"]) for src in rb.attrs["sources"])
    print(f"{args.out}: {rb.n_episodes} episodes ({counts}), {rb.n_steps} samples, {rb.n_images} images per camera"
          + (" (already merged from these datasets; left as it was)" if existed else ""))
    return 0
