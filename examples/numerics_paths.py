"""How the CPU code paths of numpy, OpenBLAS, ProxSuite and torch change the loop's numbers.

    python examples/numerics_paths.py [--ticks 1500] [--checkpoint checkpoints/whiteboard-iiwa14.pt]

Each row runs in a fresh process under its own environment (the libraries read it when they
load): the iiwa14's controller tracking a circle for ``--ticks`` ticks of 1 ms under a 3 N m push
on every joint (from tick 500) on a Pinocchio plant, one policy call on a fixed synthetic
observation, and numpy's ``exp`` / ``arctan2`` on a grid. It prints what each row ran on and how
far its numbers lie from the first row's (each library's own choice for this CPU): the largest
torque difference over all ticks (N m), the largest intent difference (mm), and whether numpy's
results are the same bits. On a CPU with AVX-512 every pinned path gives other bits; where the
libraries would pick AVX2 themselves, the ``portable`` row equals the first one except for the
convolutions (oneDNN off).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

ROWS: list[tuple[str, dict[str, str]]] = [
    ("native (each library's own choice)", {}),
    ("OpenBLAS Haswell kernels", {"OPENBLAS_CORETYPE": "Haswell"}),
    ("numpy without AVX-512", {"NPY_DISABLE_CPU_FEATURES": "AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL "
                                                          "AVX512_ICL AVX512_SPR AVX512_KNL AVX512_KNM"}),
    ("torch ATen AVX2", {"ATEN_CPU_CAPABILITY": "avx2"}),
    ("torch oneDNN AVX2", {"ONEDNN_MAX_CPU_ISA": "AVX2"}),
    ("portable (scp-wbc --numerics portable)", {"SCP_WBC_NUMERICS": "portable"}),
]

_CHILD = r"""
import scp_wbc  # first: with SCP_WBC_NUMERICS=portable it sets the libraries' settings before they load
import hashlib, json, sys
import numpy as np
from scp_wbc import numerics
from scp_wbc.control import ControllerConfig, Reference, WholeBodyController
from scp_wbc.robot import load_robot

ticks, checkpoint = int(sys.argv[1]), sys.argv[2]
robot = load_robot("iiwa14")
ctrl = WholeBodyController(robot, ControllerConfig(), dt=1e-3)
q, dq = robot.q_home.copy(), np.zeros(robot.n)
ctrl.reset(q)
T0 = robot.frame_pose(q)
taus, applied = [], np.zeros(robot.n)
for k in range(ticks):
    ref = T0.copy()
    ref[:3, 3] += 0.1 * np.array([np.sin(2e-3 * k), np.cos(2e-3 * k) - 1.0, 0.0])
    tau, _ = ctrl.update(q, dq, applied, Reference(pose=ref))
    push = np.full(robot.n, 3.0) if k >= 500 else np.zeros(robot.n)
    st = ctrl.state
    qdd = np.linalg.solve(st.M, tau + push - st.h)  # the plant: the same rigid-body model
    dq = dq + 1e-3 * qdd
    q = q + 1e-3 * dq
    applied = tau
    taus.append(tau)
out = {"report": numerics.report(), "tau": np.array(taus).tolist()}
x = np.linspace(-10.0, 10.0, 20001)
out["numpy"] = hashlib.sha1(np.exp(x).tobytes() + np.arctan2(x, x + 0.5).tobytes()).hexdigest()
if checkpoint:
    import torch
    torch.set_num_threads(1)
    from scp_wbc.policy import load_policy
    policy = load_policy(checkpoint)
    rng = np.random.default_rng(0)
    hist = {"images": {c: rng.integers(0, 255, (2, 96, 96, 3), dtype=np.uint8) for c in policy.shape_meta.cameras},
            "tool_pos": np.array([[0.6, 0.0, 0.4]] * 2), "tool_quat": np.array([[0.0, 1.0, 0.0, 0.0]] * 2),
            "joint_pos": np.full((2, robot.n), 0.3), "force_est": np.zeros(2)}
    out["intents"] = np.asarray(policy.predict(hist, seed=3).positions).tolist()
print("RESULT " + json.dumps(out))
"""


def run_row(env_extra: dict[str, str], ticks: int, checkpoint: str) -> dict:
    """One row in a fresh process: its report, torques, numpy hash and intents."""
    from scp_wbc import numerics

    env = {k: v for k, v in os.environ.items() if k not in numerics.PORTABLE_ENV and k != numerics.ENV_VAR}
    env.update(OMP_NUM_THREADS="1", MUJOCO_GL=env.get("MUJOCO_GL", "egl"), **env_extra)
    res = subprocess.run([sys.executable, "-c", _CHILD, str(ticks), checkpoint], capture_output=True, text=True,
                         cwd=ROOT, env=env, timeout=900)
    line = next((ln for ln in res.stdout.splitlines() if ln.startswith("RESULT ")), None)
    if res.returncode != 0 or line is None:
        raise SystemExit(f"row {env_extra}: failed\n{res.stderr[-3000:]}")
    return json.loads(line[len("RESULT "):])


def main() -> None:
    import numpy as np

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=1500, help="controller ticks per row (1 ms each)")
    ap.add_argument("--checkpoint", default="checkpoints/whiteboard-iiwa14.pt",
                    help="policy for the intents column ('' to leave it out)")
    args = ap.parse_args()
    rows = [(name, run_row(env, args.ticks, args.checkpoint)) for name, env in ROWS]
    base = rows[0][1]
    print(f"{args.ticks} controller ticks, one policy call ({args.checkpoint or 'none'}); differences from the first row")
    print(f"{'row':40s} {'OpenBLAS':10s} {'ProxSuite':24s} {'torch':7s} {'oneDNN':7s} {'numpy AVX-512':14s} "
          f"{'max |d tau| N m':>16s} {'max |d intent| mm':>18s} {'numpy bits':>10s}")
    for name, r in rows:
        rep = r["report"]
        dtau = float(np.max(np.abs(np.array(r["tau"]) - np.array(base["tau"]))))
        dint = (f"{1e3 * float(np.max(np.abs(np.array(r['intents']) - np.array(base['intents'])))):.3g}"
                if "intents" in r else "--")
        print(f"{name:40s} {rep['openblas_core']:10s} {rep['proxsuite_build']:24s} {rep['torch_cpu_capability']:7s} "
              f"{'on' if rep['torch_onednn'] else 'off':7s} {'on' if rep['numpy_avx512f'] else 'off':14s} "
              f"{dtau:16.3g} {dint:>18s} {'same' if r['numpy'] == base['numpy'] else 'other':>10s}")


if __name__ == "__main__":
    main()
