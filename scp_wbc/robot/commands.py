"""``scp-wbc robots [check ROBOT]`` and ``scp-wbc tasks [check TASK]``."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from scp_wbc.config import ConfigError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "robots", help="list robots, or check a robot config",
        description="Without arguments: list robots/*.yaml. 'robots check ROBOT' loads a robot (name, YAML "
                    "or URDF with --ee-frame) and checks frames, limits, Pinocchio-vs-MuJoCo kinematics, "
                    "mass and gravity torques, and whether the task surfaces are reachable. Exit 1 if a "
                    "check FAILs, 2 on bad input.")
    p.set_defaults(func=_list_robots)
    rsub = p.add_subparsers(dest="robots_command", metavar="ACTION")
    c = rsub.add_parser("check", help="validate a robot config (PASS/FAIL report)",
                        description="Validate a robot: name in robots/, a robot YAML, or a URDF (+ --ee-frame).")
    c.add_argument("robot", help="robot name, robot YAML path or URDF path")
    c.add_argument("--ee-frame", default=None, help="flange frame (required for a bare URDF)")
    c.add_argument("--samples", type=_positive_int, default=20, help="random configurations compared (default 20)")
    c.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    c.add_argument("--no-tasks", action="store_true", help="skip the reachability of tasks/*.yaml")
    c.set_defaults(func=_check_robot)

    t = sub.add_parser(
        "tasks", help="list tasks, or check a task file",
        description="Without arguments: list tasks/*.yaml. 'tasks check TASK' loads a task file strictly, "
                    "builds its surface and checks by IK that the robot (--robot) reaches its approach pose "
                    "and the surface region with the task's tool, then reports how much of each camera's "
                    "image the surface covers (WARN under 15 %) and, with --demos, how much of the surface each camera "
                    "sees past the arm over the demonstrations' configurations. Exit 1 if a check FAILs, 2 on bad input.")
    t.set_defaults(func=_list_tasks)
    tsub = t.add_subparsers(dest="tasks_command", metavar="ACTION")
    tc = tsub.add_parser("check", help="validate a task file and its reachability",
                         description="Validate a task: name in tasks/ or a task YAML path.")
    tc.add_argument("task", help="task name or task YAML path")
    tc.add_argument("--robot", default="iiwa14", help="robot name, YAML or URDF (default iiwa14)")
    tc.add_argument("--ee-frame", default=None, help="flange frame (for a bare URDF robot)")
    tc.add_argument("--grid", type=_positive_int, default=3, help="surface points per side checked (default 3)")
    tc.add_argument("--margin", type=float, default=0.05, help="distance from the surface border, m (default 0.05)")
    tc.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    tc.add_argument("--no-cameras", action="store_true",
                    help="skip the camera report (how much of each image the surface covers)")
    tc.add_argument("--demos", default=None, metavar="D.zarr",
                    help="also report, per camera, how much of the surface the arm and tool leave in view "
                         "over the robot configurations of these demonstrations (WARN under 50 %% at the "
                         "10th percentile)")
    tc.add_argument("--poses", type=_positive_int, default=40,
                    help="configurations sampled evenly from --demos (default 40)")
    tc.set_defaults(func=_check_task)


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def _description(path: Path) -> str:
    from scp_wbc.config import load_yaml

    try:
        data = load_yaml(path)
    except (ConfigError, OSError) as exc:
        return f"(unreadable: {exc})"
    text = str(data.get("description", "") or "").strip()
    return text.splitlines()[0] if text else ""


def _list(folder: Path, kind: str) -> int:
    files = sorted(folder.glob("*.yaml"))
    if not files:
        print(f"no {kind} files in {folder}")
        return 0
    width = max(len(f.stem) for f in files)
    for f in files:
        print(f"{f.stem:<{width}}  {_description(f)}")
    return 0


def _list_robots(args: argparse.Namespace) -> int:
    from scp_wbc.paths import robots_dir

    return _list(robots_dir(), "robot")


def _list_tasks(args: argparse.Namespace) -> int:
    from scp_wbc.paths import tasks_dir

    return _list(tasks_dir(), "task")


def _load_tasks() -> list:
    """All tasks/*.yaml that load (skipping nothing silently: a broken one raises)."""
    try:
        from scp_wbc.sim.task import load_task
    except ModuleNotFoundError:
        return []
    from scp_wbc.paths import tasks_dir

    return [load_task(f) for f in sorted(tasks_dir().glob("*.yaml"))]


def _report(title: str, lines) -> int:
    print(title)
    for line in lines:
        print(f"  {line}")
    failed = [line for line in lines if line.failed]
    warned = [line for line in lines if line.status == "WARN"]
    verdict = "FAIL" if failed else "PASS"
    extra = f", {len(warned)} warning(s)" if warned else ""
    print(f"{verdict}: {len(lines) - len(failed)}/{len(lines)} checks passed{extra}")
    return 1 if failed else 0


def _check_robot(args: argparse.Namespace) -> int:
    from scp_wbc.robot import load_robot
    from scp_wbc.robot.check import check_robot

    robot = load_robot(args.robot, ee_frame=args.ee_frame)
    tasks = [] if args.no_tasks else _load_tasks()
    lines = check_robot(robot, n_samples=args.samples, seed=args.seed, tasks=tasks)
    return _report(f"robot '{robot.name}' ({robot.n} joints, URDF {robot.urdf_path})", lines)


def _check_task(args: argparse.Namespace) -> int:
    try:
        from scp_wbc.sim.task import load_task
    except ModuleNotFoundError as exc:  # pragma: no cover - the task module ships with the package
        raise ConfigError(f"task files cannot be read here: {exc}") from exc
    from scp_wbc.robot import load_robot
    from scp_wbc.robot.check import CheckLine, check_reachability

    task = load_task(args.task)
    robot = load_robot(args.robot, ee_frame=args.ee_frame)
    lines = [CheckLine("load", True, f"{task.source}: surface {task.surface.type}, tool {task.tool.type}")]
    try:
        surface = task.make_surface(robot.base_pose)
        a, b = surface.size
        lo, hi = surface.height_range()
        lines.append(CheckLine("surface", True, f"{a:.2f} x {b:.2f} m, heights {lo * 100:.1f} to {hi * 100:.1f} cm, "
                                                f"centre at {[round(float(v), 3) for v in surface.point(0.0, 0.0)]} m"))
    except (ValueError, RuntimeError) as exc:
        lines.append(CheckLine("surface", False, str(exc)))
        return _report(f"task '{task.name}'", lines)
    if args.margin < 0 or 2 * args.margin >= min(a, b):
        raise ConfigError(f"--margin must be >= 0 and leave part of the {a:.2f} x {b:.2f} m surface, got {args.margin}")
    reach = check_reachability(robot, task, grid=args.grid, margin=args.margin, seed=args.seed)
    lines.append(reach)
    if reach.passed and not args.no_cameras:
        lines += _camera_lines(robot, task, args.demos, args.poses)
    return _report(f"task '{task.name}' with robot '{robot.name}'", lines)


#: a camera that shows the surface on less of its image than this gets a warning
MIN_SURFACE_FRACTION = 0.15


#: a camera that sees less of the surface than this past the arm on a tenth of the poses gets a warning
MIN_VISIBLE_SHARE = 0.5


def _demonstrated_configurations(robot, demos: str, poses: int) -> np.ndarray:
    """``poses`` joint configurations (K, n) rad taken evenly from the demonstrations ``demos``."""
    from scp_wbc.data.replay_buffer import ReplayBuffer

    q = ReplayBuffer.open(demos).read_low_dim("joint_pos")
    if q.ndim != 2 or q.shape[1] != robot.n or not len(q):
        raise ConfigError(f"{demos}: joint_pos of shape {q.shape} does not fit robot '{robot.name}' ({robot.n} joints)")
    return q[np.linspace(0, len(q) - 1, min(poses, len(q))).round().astype(int)]


def _visibility_lines(share: dict[str, np.ndarray]) -> list:
    """One line per camera: the share of the surface it sees past the arm and the tool over the
    demonstrated configurations (the views the policy is trained on)."""
    from scp_wbc.robot.check import CheckLine

    lines = []
    for c, v in share.items():
        seen = v[np.isfinite(v)]
        if not len(seen):
            lines.append(CheckLine(f"camera {c} past the arm", False, f"the surface is out of view on all {len(v)} "
                                   "demonstrated configurations", warn_only=True))
            continue
        p10 = float(np.percentile(seen, 10))
        away = f"; the surface out of view on {len(v) - len(seen)}" if len(seen) < len(v) else ""
        lines.append(CheckLine(f"camera {c} past the arm", p10 >= MIN_VISIBLE_SHARE,
                               f"sees {100 * seen.mean():.0f} % of the surface on average over {len(v)} demonstrated "
                               f"configurations, {100 * p10:.0f} % or less on a tenth of them{away}", warn_only=True))
    return lines


def _camera_lines(robot, task, demos: str | None = None, poses: int = 40) -> list:
    """One line per camera: the share of its image the surface covers at the start configuration,
    and how many pixels a stain cell spans there (the policy sees stains through these); with
    ``demos``, one more per camera from :func:`_visibility_lines` over ``poses`` of its
    configurations."""
    from scp_wbc.expert.episode import prepare_robot_and_plant, start_configuration
    from scp_wbc.robot.check import CheckLine
    from scp_wbc.sim.cameras import camera_views, surface_visibility

    qs = _demonstrated_configurations(robot, demos, poses) if demos else None
    q0 = start_configuration(robot, task)
    plant = prepare_robot_and_plant(robot, task, 0, render=True)
    try:
        views = camera_views(plant, q0, task.stains.cell_size)
        share = surface_visibility(plant, qs) if qs is not None else None
    finally:
        plant.close()
    lines = [CheckLine(f"camera {v.camera}", v.surface_fraction >= MIN_SURFACE_FRACTION,
                      f"surface on {100 * v.surface_fraction:.0f} % of the {v.image_size[1]}x{v.image_size[0]} image "
                      f"at the start pose; a {1000 * task.stains.cell_size:.0f} mm stain cell is "
                      f"{v.px_per_cell:.2f} px wide (median; cameras.framing {task.cameras.framing:g})", warn_only=True)
             for v in views]
    return lines + (_visibility_lines(share) if share is not None else [])
