"""Replay one trial of an evaluation and show how often the surface approach limit bound while
the tool pressed, and at what force.

    python examples/approach_limit_trace.py runs/eval15/windscreen/expert 0 0 [--contact-force N|none]

Plays trial K of group G again (its layout and seed; the evaluation's fixed latency) with the
controller instrumented: at every tick with a contact frame it records the estimated normal
force, the force task's command and whether the approach row bound the QP's solution.
``--contact-force`` sets ``controller.approach_limit.contact_force`` for the replay (``none``:
the command's excess over the measured force is counted however hard the tool presses).
Prints, over the ticks where the tool pressed (estimated force above 3 N): the share where the
row bound, and the median force and command (N); with ``--window T0 T1`` (s) also that window.
``--terms T0 T1`` (s) prints the row every 10 ms in that span: the tool's normal velocity and the
speed the limit allows (m/s, negative: into the surface), the estimated force (N), the row's bound
on the normal acceleration and its part from the velocity error alone, ``-(s + v_n) / brake_time``
(m/s^2; the rest is the predicted effect of the forces the QP does not see, chiefly the measured
contact force, and the path's curvature), the normal acceleration the plant then realised
(m/s^2, from the next tick's velocity) and the binding rows.
"""

from __future__ import annotations

import argparse

import numpy as np

from scp_wbc.control.controller import WholeBodyController
from scp_wbc.control.limits.surface_approach_limit import SurfaceApproachLimit
from scp_wbc.eval.episode import run_trial
from scp_wbc.eval.loop_eval import spec_setup, trial_replay
from scp_wbc.eval.runner import Disturbances


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("eval_dir", help="evaluation directory (spec.json)")
    ap.add_argument("group", type=int)
    ap.add_argument("trial", type=int)
    ap.add_argument("--contact-force", default=None, help="N, or 'none'; default: the task file's")
    ap.add_argument("--window", type=float, nargs=2, default=None, metavar=("T0", "T1"))
    ap.add_argument("--terms", type=float, nargs=2, default=None, metavar=("T0", "T1"),
                    help="print the row's terms every 10 ms between T0 and T1 s")
    args = ap.parse_args()
    rp = trial_replay(args.eval_dir, args.group, args.trial, restore=True)
    if rp.unrestored:
        print(f"note: left at today's value (the task file changed since the evaluation): {', '.join(rp.unrestored)}")
    if args.contact_force is not None:  # after the restored settings: the flag wins over the record
        value = "null" if args.contact_force.lower() == "none" else repr(float(args.contact_force))
        rp = rp.overriding([f"approach_limit.contact_force={value}"])
    spec = rp.spec
    setup = spec_setup(spec)
    contact_force = rp.controller()["approach_limit"]["contact_force"]  # what the replay runs with

    ticks: list[tuple[int, float, float, bool]] = []  # (tick, force N, command N, row bound)
    count = [0]
    rows: dict[int, dict] = {}  # tick -> the approach row's terms (--terms)
    solve, update = WholeBodyController._approach_solve, WholeBodyController.update
    bounds = SurfaceApproachLimit.compute_bounds

    def recording_bounds(self, state, dt, bias=None):
        b = bounds(self, state, dt, bias)
        if args.terms is not None:
            v_n = float(self.normal @ state.J[:3] @ state.dq)
            s = float(self.allowed_speed(self.height(state), self.force))
            rows[count[0]] = {"v_n": v_n, "s": s, "f": float(self.force), "lower": float(b.lower[0]),
                              "braking": -(s + v_n) / self.brake_time}
        return b

    def recording_solve(self, res, state, contact, normal, f_cmd, problem):
        out = solve(self, res, state, contact, normal, f_cmd, problem)
        ticks.append((count[0], self.approach_limit.force, float(f_cmd), out[1] == "approach"))
        return out

    def counting_update(self, *a, **k):
        count[0] += 1
        tau, status = update(self, *a, **k)
        if count[0] in rows:
            rows[count[0]]["active"] = list(status.active_limits)
        return tau, status

    WholeBodyController._approach_solve, WholeBodyController.update = recording_solve, counting_update
    SurfaceApproachLimit.compute_bounds = recording_bounds
    try:
        loop = spec.loop_config()
        log, _ = run_trial(setup, seed=rp.seed, layout=rp.layout, loop=loop,
                           disturbances=Disturbances(**dict(spec.disturbances)))
    finally:
        WholeBodyController._approach_solve, WholeBodyController.update = solve, update
        SurfaceApproachLimit.compute_bounds = bounds
    if not ticks:
        print("no tick with a contact frame and the approach limit on")
        return
    k, f, cmd, bound = (np.array(c) for c in zip(*ticks))
    t = (k - 1) * loop.dt  # s of simulated time (one controller tick per plant step)
    print(f"{spec.method} on {setup.task.name}, group {args.group} trial {args.trial}, contact_force "
          f"{contact_force}: ended {log.meta['ended']} after {log.meta['sim_time']:.1f} s, "
          f"{len(log.meta.get('cells_left_xy') or [])} cells left")
    windows = [("pressing", f > 3.0)]
    if args.window is not None:
        windows.append((f"pressing in {args.window[0]:g}-{args.window[1]:g} s",
                        (f > 3.0) & (t >= args.window[0]) & (t < args.window[1])))
    for name, m in windows:
        if not m.any():
            print(f"{name}: no tick")
            continue
        print(f"{name}: {int(m.sum())} ticks, row bound {100 * bound[m].mean():.1f} %, force median "
              f"{np.median(f[m]):.2f} N, command median {np.median(cmd[m]):.2f} N")
    if args.terms is not None:
        _print_terms(rows, loop.dt, *args.terms)


def _print_terms(rows: dict[int, dict], dt: float, t0: float, t1: float) -> None:
    every = max(1, round(0.01 / dt))
    print("t (s)    v_n    allowed  force   bound  braking  realised  binding rows")
    for k in sorted(rows):
        t = (k - 1) * dt
        if not t0 <= t < t1 or k % every or k + 1 not in rows:
            continue
        r = rows[k]
        realised = (rows[k + 1]["v_n"] - r["v_n"]) / dt
        print(f"{t:7.3f} {r['v_n']:7.3f} {-r['s']:7.3f} {r['f']:6.1f} {r['lower']:7.2f} {r['braking']:7.2f} "
              f"{realised:8.2f}  {' '.join(r.get('active', []))}")


if __name__ == "__main__":
    main()
