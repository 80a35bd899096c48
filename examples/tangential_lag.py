"""How far the tool trails its reference along the surface, with and without the friction feed-forward.

    python examples/tangential_lag.py --slide                      # the controller-test slide, three tasks
    python examples/tangential_lag.py runs/eval38/freeform/expert  # from an evaluation's run logs

``--slide`` presses the iiwa14's tool at 10 N on each task's surface and slides it 20 cm at
0.1 m/s (the scenario of ``tests/control``), with ``controller.force.friction_compensation`` 0
and 1, and prints the tool's mean lag behind its reference along the slide (mm, steady sliding)
and the mean ground-truth normal force. Given evaluation directories (``eval --save-logs``), it
reads every run log under DIR/logs and prints the tool's distance from its reference in the
plane normal to the tool axis while in contact (median and 95th percentile, mm).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from scp_wbc.eval.log import RunLog


def _tool_axis(quat_wxyz: np.ndarray) -> np.ndarray:
    """(T, 3) tool z axes, world, from (T, 4) unit quaternions (w, x, y, z)."""
    w, x, y, z = quat_wxyz.T
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)


def log_lag(eval_dir: str) -> tuple[int, np.ndarray]:
    """(number of logs with a reference, tangential lag of every in-contact sample in m)."""
    lags = []
    for f in sorted(Path(eval_dir, "logs").glob("*.npz")):
        log = RunLog.load(f)
        if log.ref_pos is None:
            continue
        m = np.asarray(log.in_contact, bool)
        e = log.ref_pos[m] - log.tool_pos[m]
        z = _tool_axis(log.tool_quat[m])
        lags.append(np.linalg.norm(e - np.sum(e * z, axis=1, keepdims=True) * z, axis=1))
    return len(lags), (np.concatenate(lags) if lags else np.zeros(0))


def slide(task: str, compensation: float) -> tuple[float, float]:
    """(mean lag m over steady sliding, mean normal force N) of the controller-test slide."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "control"))
    from control_scenarios import press_and_slide

    def edit(cfg):
        cfg.force.friction_compensation = compensation

    rec: dict = {}
    f_gt, _, _, _ = press_and_slide("iiwa14", task, config_edit=edit, record=rec)
    return float(np.mean(rec["lag"][500:2000])), float(np.mean(f_gt))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dirs", nargs="*", help="evaluation directories with run logs")
    ap.add_argument("--slide", action="store_true", help="the controller-test slide on the three tasks")
    args = ap.parse_args()
    if not args.slide and not args.dirs:
        ap.error("give --slide or evaluation directories")
    if args.slide:
        for task in ("whiteboard", "freeform", "windscreen"):
            for comp in (0.0, 1.0):
                lag, f = slide(task, comp)
                print(f"{task:10s} friction_compensation={comp:g}: lag {1e3 * lag:6.2f} mm, normal force {f:5.2f} N")
    for d in args.dirs:
        n, lag = log_lag(d)
        if not n:
            print(f"{d}: no run log with a reference")
            continue
        print(f"{d}: {n} logs, tool off its reference in contact: median {1e3 * np.median(lag):.2f} mm, "
              f"p95 {1e3 * np.percentile(lag, 95):.2f} mm")


if __name__ == "__main__":
    main()
