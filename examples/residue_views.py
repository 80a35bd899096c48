"""What the cameras showed of the stain each failed trial of an evaluation left, at its end.

    python examples/residue_views.py runs/eval/whiteboard/scp [--cameras wrist side] [--crop 84 84]
        [--checkpoint checkpoints/whiteboard-iiwa14.pt]

Reads ``DIR/trials.jsonl`` and the run logs ``DIR/logs/g*_t*.npz`` (``eval --save-logs``),
rebuilds each failed trial's last state and renders the residue (``scp_wbc.eval.residue``):
per camera, the pixels that change when it is wiped off and the largest change (0-765).
With ``--checkpoint`` it also asks the policy (its own cameras, the trial's last two
proprioception samples, 4 noise seeds) how far its intents move when the residue is shown
against wiped off, and, for scale, when the trial's whole stain layout is shown.
Set ``MUJOCO_GL=egl`` on a machine without a display.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from scp_wbc.eval.log import RunLog
from scp_wbc.eval.residue import dirty_mask, intent_shift, log_residue_views, log_stain_field, seen


def _images(plant, task, field, mask, cameras):
    from scp_wbc.expert.episode import StainDrawer

    field.dirty = mask
    field.version += 1
    StainDrawer(plant, field, task.stains.color).draw(force=True)
    return {c: np.stack([plant.render(c)] * 2) for c in cameras}


def _response(policy, plant, log) -> tuple[float, float]:
    """(intent shift with the residue, with the whole layout), m, at the log's last state."""
    from scp_wbc.sim.task import load_task

    task = load_task(log.meta["task"])
    cams = list(policy.shape_meta.cameras)
    field = log_stain_field(log, task)
    whole = field.dirty.copy()
    left = dirty_mask(field.xs, field.ys, log.meta["cells_left_xy"], field.cell_size)
    before = plant.stain_texture()
    clean = _images(plant, task, field, np.zeros_like(left), cams)
    shown = _images(plant, task, field, left, cams)
    layout = _images(plant, task, field, whole, cams)
    plant.set_stain_texture(before)
    hist = {"tool_pos": log.tool_pos[-2:], "tool_quat": log.tool_quat[-2:], "joint_pos": log.q[-2:],
            "force_est": log.force_est[-2:]}
    return intent_shift(policy, hist, shown, clean), intent_shift(policy, hist, layout, clean)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--cameras", nargs="+", default=["wrist", "front", "side"])
    ap.add_argument("--crop", nargs=2, type=int, default=None, metavar=("H", "W"),
                    help="the policy's centre crop in rendered pixels (the cpu preset: 84 84)")
    ap.add_argument("--checkpoint", type=Path, default=None, help="the policy, to ask whether it reacts")
    args = ap.parse_args()
    policy = None
    if args.checkpoint is not None:
        import torch

        from scp_wbc.policy.checkpoint import load_policy

        torch.set_num_threads(1)
        policy = load_policy(args.checkpoint)
    plant, unseen, failed, px = None, 0, 0, []
    for line in (args.dir / "trials.jsonl").read_text().splitlines():
        r = json.loads(line)
        if r["success"] or not r.get("cells_left"):
            continue
        log = RunLog.load(args.dir / "logs" / f"g{r['group']}_t{r['trial']}.npz")
        views, plant = log_residue_views(log, args.cameras, plant, crop=args.crop)
        failed += 1
        unseen += not seen(views)
        px.append(max(v.in_crop for v in views))
        shown = "  ".join(f"{v.camera} {v.pixels:3d} px, {v.in_crop:3d} in the crop (max {v.max_delta:3d})"
                          for v in views)
        if policy is not None:
            a, b = _response(policy, plant, log)
            shown += f"  intents move {1e3 * a:5.1f} mm (whole layout {1e3 * b:5.1f})"
        print(f"g{r['group']}_t{r['trial']}: {r['cells_left']:4d} cells left  {shown}", flush=True)
    print(f"{failed} failed trials left cells; no camera of {args.cameras} showed the residue in {unseen}; "
          f"the camera that showed most: median {np.median(px) if px else float('nan'):.0f} px, "
          f"{sum(p <= 8 for p in px)} of them 8 px or fewer")


if __name__ == "__main__":
    main()
