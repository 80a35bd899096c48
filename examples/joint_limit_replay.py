"""Which trials of an evaluation came near a joint limit, and one trial replayed with the joint
limits counting the external torque or not.

    python examples/joint_limit_replay.py runs/eval16r/windscreen/scp --near 0.2
    python examples/joint_limit_replay.py runs/eval25/windscreen/scp --trial 2 4 [--external-torque off]
    python examples/joint_limit_replay.py runs/eval25/windscreen/scp --trial 2 4 --velocity-external-torque on

``--near D`` reads the run logs under DIR/logs (``eval --save-logs``) and lists each trial in
which a joint came within D rad of the limit the controller keeps it inside (the robot file's
working range less the task's ``controller.limits.position_margin``), with the joint (from 1)
and how the trial ended. ``--trial G K`` plays trial K of group G again (its layout, seed and the
evaluation's fixed latency) with ``controller.limits.external_torque`` (the position limit) and
``velocity_external_torque`` (the velocity limit) set as given (default: the task file's), prints
how it ended, its unsafe events, how far each joint stayed from its hardware limits, each joint's
highest speed as a share of its v_max, and whether it repeated the saved run log bit for bit.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from scp_wbc.eval.log import RunLog


def near_limits(eval_dir: str, distance: float) -> None:
    """Print the trials of ``eval_dir`` whose joints came within ``distance`` rad of the kept limits."""
    from scp_wbc.eval.loop_eval import load_spec
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.task import load_task

    files = sorted(Path(eval_dir, "logs").glob("g*_t*.npz"))
    if not files:
        raise SystemExit(f"{eval_dir}: no run logs under logs/ (run eval with --save-logs)")
    spec = load_spec(eval_dir)
    robot = load_robot(spec.robot, ee_frame=spec.ee_frame)
    margin = load_task(spec.task).controller.limits.position_margin  # the margin the trials ran with
    lo, hi = robot.work_min + margin, robot.work_max - margin
    listed = []
    for f in files:
        log = RunLog.load(f)
        gap = np.minimum(hi - log.q, log.q - lo).min(axis=0)  # (n,) closest approach per joint, rad
        j = int(np.argmin(gap))
        if gap[j] < distance:
            listed.append(f"  {f.stem}: joint {j + 1} within {gap[j]:+.3f} rad, ended {log.meta.get('ended')}")
    print(f"{eval_dir}: {len(files)} trials, {len(listed)} within {distance:g} rad of a kept joint limit")
    print("\n".join(listed))


def replay(eval_dir: str, group: int, trial: int, external_torque: bool | None,
           velocity_external_torque: bool | None = None) -> None:
    """Play one trial again and report its outcome and joint-limit clearance."""
    from scp_wbc.eval.episode import run_trial
    from scp_wbc.eval.loop_eval import spec_setup, trial_replay
    from scp_wbc.eval.runner import Disturbances

    rp = trial_replay(eval_dir, group, trial, restore=True)
    if rp.unrestored:
        print(f"note: left at today's value (the task file changed since the evaluation): {', '.join(rp.unrestored)}")
    # the flags go after the restored settings, so that they win over what the evaluation recorded
    flags = {"external_torque": external_torque, "velocity_external_torque": velocity_external_torque}
    rp = rp.overriding([f"limits.{k}={str(v).lower()}" for k, v in flags.items() if v is not None])
    spec = rp.spec
    setup = spec_setup(spec)
    limits = rp.controller()["limits"]  # what the replay runs with
    loop = spec.loop_config()
    log, _ = run_trial(setup, seed=rp.seed, layout=rp.layout, loop=loop,
                       disturbances=Disturbances(**dict(spec.disturbances)))
    r = setup.robot
    clearance = np.minimum(r.q_max - log.q, log.q - r.q_min).min(axis=0)
    print(f"{spec.method} on {setup.task.name}, group {group} trial {trial}, external_torque "
          f"{limits['external_torque']}, velocity_external_torque {limits['velocity_external_torque']}: "
          f"ended {log.meta['ended']} after {log.meta['sim_time']:.3f} s, "
          f"{len(log.meta.get('cells_left_xy') or [])} cells left, peak force {float(log.force_gt.max()):.1f} N")
    print("unsafe events:", ", ".join(f"{e['kind']} at {e['time']:.3f} s ({e['detail']})" for e in log.events)
          or "none")
    print("closest to the hardware limits (rad, per joint):", " ".join(f"{c:+.4f}" for c in clearance))
    speed = np.abs(log.dq).max(axis=0) / r.v_max
    print("highest speed, share of v_max (per joint):", " ".join(f"{s:.4f}" for s in speed))
    saved = Path(eval_dir, "logs", f"g{group}_t{trial}.npz")
    if saved.is_file():
        old = RunLog.load(saved)
        same = old.q.shape == log.q.shape and np.array_equal(old.q, log.q) and np.array_equal(old.tau, log.tau)
        print(f"the saved run log (ended {old.meta.get('ended')} after {old.meta.get('sim_time', float('nan')):.3f} s): "
              f"{'repeated bit for bit' if same else 'not repeated'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("eval_dir", help="evaluation directory (spec.json, logs/)")
    ap.add_argument("--near", type=float, default=None, metavar="D", help="list trials within D rad of a limit")
    ap.add_argument("--trial", type=int, nargs=2, default=None, metavar=("G", "K"), help="replay this trial")
    ap.add_argument("--external-torque", choices=("on", "off"), default=None,
                    help="controller.limits.external_torque for the replay (default: the task file's)")
    ap.add_argument("--velocity-external-torque", choices=("on", "off"), default=None,
                    help="controller.limits.velocity_external_torque for the replay (default: the task file's)")
    args = ap.parse_args()
    if (args.near is None) == (args.trial is None):
        ap.error("give one of --near D or --trial G K")
    if args.near is not None:
        near_limits(args.eval_dir, args.near)
    else:
        def flag(v: str | None) -> bool | None:
            return None if v is None else v == "on"

        replay(args.eval_dir, args.trial[0], args.trial[1], flag(args.external_torque),
               flag(args.velocity_external_torque))


if __name__ == "__main__":
    main()
