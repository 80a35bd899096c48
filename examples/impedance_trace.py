"""Replay one impedance-mode trial (ACP) and split its normal force into the law's spring and damping.

    python examples/impedance_trace.py runs/eval61/windscreen/acp 3 2 [--at T]

Plays trial K of group G again (its layout and seed; the evaluation's fixed latency) with the
controller's impedance law watched at every tick. For the moment of each unsafe event (or
``--at T`` s; without either, the moment of the highest measured force) and for the last contact
onset before it, prints the stiffness ``k`` along the stiffness frame's z (the tool axis, N/m),
the virtual target's distance along that axis (mm), the tool's and the reference's speed into
the surface (mm/s, along the true surface's normal), and what the law pushes into the surface
(N): its spring along the tool axis, its spring across it (the tangential stiffness, which
presses wherever the tool axis leans off the normal), its damping and their sum, beside the
measured normal force. A damping force into the surface comes from a reference that moves into
it faster than the tool does. What the law's sum leaves of the measured force is dynamic: the
arm meeting the contact while it still moves into it (``mass_kg``, the arm's apparent mass at
the tool along the normal, ``1 / (n^T J_v M^-1 J_v^T n)``, grows as the arm stretches towards a
singularity along ``n``) and the contact's own damping.
"""

from __future__ import annotations

import argparse

import numpy as np

from scp_wbc.control.controller import WholeBodyController
from scp_wbc.eval.episode import run_trial
from scp_wbc.eval.loop_eval import spec_setup, trial_replay
from scp_wbc.eval.runner import Disturbances

COLUMNS = ("k", "target_mm", "tool_mm_s", "ref_mm_s", "spring_z_N", "spring_xy_N", "damping_N", "law_N", "mass_kg")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("eval_dir", help="evaluation directory (spec.json)")
    ap.add_argument("group", type=int)
    ap.add_argument("trial", type=int)
    ap.add_argument("--at", type=float, default=None, metavar="T", help="episode time to report, s")
    args = ap.parse_args()
    rp = trial_replay(args.eval_dir, args.group, args.trial, restore=True)
    spec = rp.spec
    setup = spec_setup(spec)
    if rp.unrestored:
        print(f"note: left at today's value (the task file changed since the evaluation): {', '.join(rp.unrestored)}")

    ticks: list[np.ndarray] = []  # per tick: k, target along z (m), p, v, ref v, spring z / xy, damping (world N)
    update = WholeBodyController.update

    def watched(self, q, dq, tau_measured, reference, contact=None):
        out = update(self, q, dq, tau_measured, reference, contact)
        frame, k = reference.stiffness_frame, reference.stiffness
        if self.config.mode != "impedance" or frame is None or k is None:
            ticks.append(np.full(29, np.nan))
            return out
        R = np.asarray(frame, float)
        law, s = self.impedance, self.state
        spring = R @ law.spring[:3]
        spring_z = R[:, 2] * law.spring[2]
        ticks.append(np.concatenate([[k[2], R[:, 2] @ (reference.pose[:3, 3] - s.p)], s.p, s.twist[:3],
                                     reference.twist[:3], spring_z, spring - spring_z, R @ law.damping[:3],
                                     (s.J[:3] @ np.linalg.solve(s.M, s.J[:3].T)).ravel()]))
        return out

    WholeBodyController.update = watched
    try:
        loop = spec.loop_config()
        log, result = run_trial(setup, seed=rp.seed, layout=rp.layout, loop=loop,
                                disturbances=Disturbances(**dict(spec.disturbances)))
    finally:
        WholeBodyController.update = update
    rows = np.array(ticks)
    if not np.isfinite(rows).any():
        print(f"{spec.method} ran no impedance tick with a stiffness frame: nothing to split")
        return
    print(f"{spec.method} on {setup.task.name}, group {args.group} trial {args.trial}: ended {log.meta['ended']} "
          f"after {log.meta['sim_time']:.2f} s")
    if args.at is not None:
        moments = [(args.at, "asked")]
    elif log.events:
        moments = [(float(e["time"]), f"{e['kind']}: {e['detail']}") for e in log.events]
    else:
        i = int(np.argmax(log.force_gt))
        moments = [(float(log.time[i]), f"highest force {log.force_gt[i]:.1f} N")]
    t = np.asarray(log.time, float)
    contact = np.asarray(log.in_contact, bool)
    onsets = t[np.flatnonzero(contact[1:] & ~contact[:-1]) + 1]
    print(f"{'':>22}" + "  ".join(f"{c:>11}" for c in (*COLUMNS, "force_N")))
    for when, what in moments:
        before = onsets[onsets <= when]
        print(what)
        points = [(f"contact onset {before[-1]:.3f} s", before[-1])] if len(before) else []
        points.append((f"{when:.3f} s", when))
        for name, ti in points:
            r = rows[min(len(rows) - 1, int(round(ti / loop.dt)))]  # the i-th tick runs at i dt
            if not np.isfinite(r).all():
                print(f"{name:>22}  (not an impedance tick)")
                continue
            x, y, _ = result.surface.project(r[2:5])
            into = -np.asarray(result.surface.normal(x, y), float)
            sz, sxy, dmp = into @ r[11:14], into @ r[14:17], into @ r[17:20]
            mass = 1.0 / float(into @ r[20:29].reshape(3, 3) @ into)
            vals = (r[0], 1e3 * r[1], 1e3 * (into @ r[5:8]), 1e3 * (into @ r[8:11]), sz, sxy, dmp, sz + sxy + dmp,
                    mass, float(np.interp(ti, t, log.force_gt)))
            print(f"{name:>22}" + "  ".join(f"{v:11.1f}" for v in vals))


if __name__ == "__main__":
    main()
