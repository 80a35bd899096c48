"""What the cameras showed of the stain each failed trial of an evaluation left, at its end.

    python examples/residue_views.py runs/eval/whiteboard/scp [--cameras wrist side] [--crop 84 84]

Reads ``DIR/trials.jsonl`` and the run logs ``DIR/logs/g*_t*.npz`` (``eval --save-logs``),
rebuilds each failed trial's last state and renders the residue (``scp_wbc.eval.residue``):
per camera, the pixels that change when it is wiped off and the largest change (0-765).
Set ``MUJOCO_GL=egl`` on a machine without a display.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from scp_wbc.eval.log import RunLog
from scp_wbc.eval.residue import log_residue_views, seen


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--cameras", nargs="+", default=["wrist", "front", "side"])
    ap.add_argument("--crop", nargs=2, type=int, default=None, metavar=("H", "W"),
                    help="the policy's centre crop in rendered pixels (the cpu preset: 84 84)")
    args = ap.parse_args()
    plant, unseen, failed = None, 0, 0
    for line in (args.dir / "trials.jsonl").read_text().splitlines():
        r = json.loads(line)
        if r["success"] or not r.get("cells_left"):
            continue
        log = RunLog.load(args.dir / "logs" / f"g{r['group']}_t{r['trial']}.npz")
        views, plant = log_residue_views(log, args.cameras, plant, crop=args.crop)
        failed += 1
        unseen += not seen(views)
        shown = "  ".join(f"{v.camera} {v.pixels:3d} px, {v.in_crop:3d} in the crop (max {v.max_delta:3d})"
                          for v in views)
        print(f"g{r['group']}_t{r['trial']}: {r['cells_left']:4d} cells left  {shown}")
    print(f"{failed} failed trials left cells; no camera of {args.cameras} showed the residue in {unseen}")


if __name__ == "__main__":
    main()
