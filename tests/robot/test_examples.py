"""The scripts in examples/ run against the current APIs (tiny sizes)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def run_example(name: str, *args: str, cwd: Path) -> str:
    res = subprocess.run([sys.executable, str(ROOT / "examples" / name), *args], capture_output=True, text=True,
                         timeout=300, cwd=cwd, env=ENV)
    assert res.returncode == 0, res.stderr[-3000:]
    return res.stdout


def test_panda_press_reaches_the_force(tmp_path):
    out = run_example("controller_panda_press.py", "--seconds", "1.8", "--force", "12", cwd=tmp_path)
    final = float(re.search(r"final normal force ([0-9.]+) N", out).group(1))
    assert abs(final - 12.0) < 2.0, out


def test_fit_surface_from_points(tmp_path):
    out = run_example("fit_surface_from_points.py", "--n", "600", "--grid", "8", "--out", str(tmp_path / "s.npz"),
                      cwd=tmp_path)
    median_mm = float(re.search(r"distance to the fit median ([0-9.]+) mm", out).group(1))
    assert median_mm < 2.0 and (tmp_path / "s.npz").is_file()


def test_train_tiny_policy(tmp_path):
    out = run_example("train_tiny_policy.py", "--steps", "4", "--out", str(tmp_path / "p.pt"), cwd=tmp_path)
    assert (tmp_path / "p.pt").is_file()
    assert "intents (16 poses" in out
