"""Portable numerics: every CPU-dispatched library of the loop on its AVX2 path, in the CLI's
process and in the evaluation's worker processes; native leaves each library to its own choice."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from scp_wbc import numerics

ROOT = Path(__file__).resolve().parents[2]
PORTABLE = {"mode": "portable", "numpy_avx512f": False, "openblas_core": "Haswell",
            "proxsuite_build": "proxsuite_pywrap_avx2", "torch_cpu_capability": "AVX2", "torch_onednn": False}


def _env(**extra: str) -> dict[str, str]:
    """This environment without any numerics setting, plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if k not in numerics.PORTABLE_ENV and k != numerics.ENV_VAR}
    env.update(MUJOCO_GL="egl", OMP_NUM_THREADS="1", **extra)
    return env


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "scp_wbc.cli", *args], capture_output=True, text=True,
                          timeout=600, cwd=ROOT, env=env or _env())


def test_portable_pins_every_library_to_its_avx2_path():
    for args, env in ((("--numerics", "portable", "numerics", "--json"), _env()),
                      (("numerics", "--json"), _env(SCP_WBC_NUMERICS="portable"))):
        res = _cli(*args, env=env)
        assert res.returncode == 0, res.stderr[-2000:]
        assert json.loads(res.stdout.splitlines()[-1]) == PORTABLE


def test_native_changes_nothing_the_libraries_choose():
    """scp-wbc's native report equals what numpy, OpenBLAS, ProxSuite and torch pick in a process
    that never imports scp_wbc."""
    res = _cli("numerics", "--json")
    assert res.returncode == 0, res.stderr[-2000:]
    ours = json.loads(res.stdout.splitlines()[-1])
    probe = ("import ctypes, glob, json, os, numpy, proxsuite, torch\n"
             "from numpy._core._multiarray_umath import __cpu_features__ as f\n"
             "lib = ctypes.CDLL(glob.glob(os.path.join(os.path.dirname(numpy.__file__), '..', 'numpy.libs', "
             "'*openblas*'))[0])\n"
             "fn = lib.scipy_openblas_get_corename64_; fn.restype = ctypes.c_char_p\n"
             "print(json.dumps({'numpy_avx512f': bool(f['AVX512F']), 'openblas_core': fn().decode(),\n"
             "  'proxsuite_build': proxsuite._submodule.__name__.rsplit('.', 1)[-1],\n"
             "  'torch_cpu_capability': torch.backends.cpu.get_cpu_capability(),\n"
             "  'torch_onednn': bool(torch.backends.mkldnn.enabled)}))\n")
    plain = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, env=_env())
    assert plain.returncode == 0, plain.stderr[-2000:]
    assert ours == {"mode": "native", **json.loads(plain.stdout)}


def test_portable_requested_too_late_or_unknown_is_an_error(monkeypatch):
    monkeypatch.delenv(numerics.ENV_VAR, raising=False)
    with pytest.raises(numerics.NumericsError, match="before numpy"):
        numerics.request("portable")  # numpy is loaded in this process: its kernels are chosen
    assert numerics.ENV_VAR not in os.environ
    with pytest.raises(numerics.NumericsError, match="expected one of"):
        numerics.request("fast")
    monkeypatch.setenv(numerics.ENV_VAR, "portable")
    with pytest.raises(numerics.NumericsError, match="unset it"):
        numerics.request("native")
    monkeypatch.setenv(numerics.ENV_VAR, "fast")
    with pytest.raises(numerics.NumericsError, match="SCP_WBC_NUMERICS='fast'"):
        numerics.mode()
    res = _cli("--numerics", "fast", "numerics")
    assert res.returncode == 2 and "invalid choice: 'fast'" in res.stderr


def test_evaluation_workers_run_on_the_portable_paths(tmp_path):
    """Two worker processes of ``scp-wbc --numerics portable eval`` record the AVX2 paths with each
    trial, and ``compare`` against a native run of the same trials names the difference."""
    runs = {}
    for mode in ("portable", "native"):
        out = tmp_path / mode
        res = _cli("--numerics", mode, "eval", "--task", "whiteboard", "--method", "expert", "--closed-loop",
                   "--groups", "1", "--trials", "2", "--workers", "2", "--time-budget", "0.5", "--latency", "0.05",
                   "--no-progress", "--out", str(out))
        assert res.returncode == 0, res.stderr[-3000:]
        runs[mode] = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    assert len(runs["portable"]) == 2 and all(r["numerics"] == PORTABLE for r in runs["portable"])
    assert all(r["numerics"]["mode"] == "native" for r in runs["native"])
    res = _cli("compare", str(tmp_path / "native"), str(tmp_path / "portable"))
    assert res.returncode == 0, res.stderr[-2000:]
    assert "numerics:" in res.stdout and "portable: OpenBLAS Haswell, torch AVX2" in res.stdout


def test_a_benchmark_takes_its_own_options_after_the_numerics_flag():
    res = _cli("--numerics", "portable", "bench", "mapping", "--json", "--repeats", "2")
    assert res.returncode == 0, res.stderr[-2000:]
    figs = [json.loads(line) for line in res.stdout.splitlines() if line.startswith("{")]
    assert any(f["figure"] == "map_segment_median" and f["value"] > 0 for f in figs)
