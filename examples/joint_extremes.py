"""How far one joint went in each trial of an evaluation, and which trials passed a given angle.

    python examples/joint_extremes.py runs/eval15/windscreen/scp [more evaluation dirs] [--joint 4] [--above -0.35] [--trials K]

Reads every run log under DIR/logs (``eval --save-logs``); ``--joint`` counts from 1 (the iiwa's
elbow is joint 4); ``--trials K`` keeps trials 0..K-1 of each group. Prints the largest angle
(rad) over all trials, and each trial whose largest angle is above ``--above`` with how it ended
and when it first passed 0 rad (a flip of the iiwa's elbow), if it did.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from scp_wbc.eval.log import RunLog


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("evals", nargs="+", help="evaluation directories (with logs/g<G>_t<K>.npz)")
    ap.add_argument("--joint", type=int, default=4, help="joint number, from 1 (default 4)")
    ap.add_argument("--above", type=float, default=-0.35, help="list trials whose largest angle is above this (rad)")
    ap.add_argument("--trials", type=int, default=None, help="only trials 0..K-1 of each group")
    args = ap.parse_args()
    j = args.joint - 1
    for ev in args.evals:
        largest, listed = [], []
        for f in sorted(Path(ev, "logs").glob("g*_t*.npz")):
            if args.trials is not None and int(f.stem.rsplit("_t", 1)[1]) >= args.trials:
                continue
            log = RunLog.load(f)
            q = np.asarray(log.q)[:, j]
            largest.append(float(q.max()))
            if q.max() > args.above:
                cross = np.flatnonzero(q > 0.0)
                when = f", past 0 rad at {float(log.time[cross[0]]):.1f} s" if len(cross) else ""
                listed.append(f"  {f.stem}: largest {q.max():+.2f} rad, ended {log.meta.get('ended')}{when}")
        if not largest:
            print(f"{ev}: no run log")
            continue
        print(f"{ev}: {len(largest)} trials, joint {args.joint} largest {max(largest):+.2f} rad; "
              f"{len(listed)} above {args.above:+.2f} rad")
        for line in listed:
            print(line)


if __name__ == "__main__":
    main()
