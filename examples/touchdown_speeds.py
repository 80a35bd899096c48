"""Touch-down speeds of an evaluation: how fast the tool met the surface at each contact onset.

    python examples/touchdown_speeds.py runs/eval13/windscreen/expert [more evaluation dirs] [--trials K]

Reads every run log under DIR/logs (``eval --save-logs``); ``--trials K`` keeps trials 0..K-1 of
each group. Prints the count, median, 95th percentile and maximum (mm/s) and the share above
0.1 m/s.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from scp_wbc.eval.log import RunLog
from scp_wbc.eval.metrics import touchdown_speeds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("evals", nargs="+", help="evaluation directories (with logs/g<G>_t<K>.npz)")
    ap.add_argument("--trials", type=int, default=None, help="only trials 0..K-1 of each group")
    args = ap.parse_args()
    for ev in args.evals:
        speeds = []
        for f in sorted(Path(ev, "logs").glob("g*_t*.npz")):
            if args.trials is not None and int(f.stem.rsplit("_t", 1)[1]) >= args.trials:
                continue
            speeds.append(touchdown_speeds(RunLog.load(f)))
        v = np.concatenate(speeds) if speeds else np.zeros(0)
        if not len(v):
            print(f"{ev}: no touch-down")
            continue
        print(f"{ev}: {len(v)} touch-downs, median {1e3 * np.median(v):.0f} mm/s, 95th percentile "
              f"{1e3 * np.percentile(v, 95):.0f}, max {1e3 * v.max():.0f}, above 0.1 m/s {100 * np.mean(v > 0.1):.1f} %")


if __name__ == "__main__":
    main()
