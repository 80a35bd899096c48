"""The scripts in examples/ run against the current APIs (tiny sizes)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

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


def test_joint_extremes_lists_the_trial_whose_elbow_flipped(tmp_path):
    from scp_wbc.eval.log import RunLog

    T, n = 121, 7
    t = np.arange(T) / 120

    def log(q4_end: float, ended: str) -> RunLog:
        q = np.zeros((T, n))
        q[:, 3] = np.linspace(-1.4, q4_end, T)
        z = np.zeros(T)
        return RunLog(time=t, q=q, dq=np.zeros((T, n)), tau=np.zeros((T, n)), tool_pos=np.zeros((T, 3)),
                      tool_quat=np.tile([1.0, 0, 0, 0], (T, 1)), force_est=z, force_gt=z,
                      in_contact=z.astype(bool), contact_cmd=z.astype(bool), stroke_id=-np.ones(T, np.int32),
                      stains_remaining=np.zeros(T, np.int32), surface_distance=z, ori_error=z,
                      events=[], meta={"ended": ended})

    log(0.6, "budget").save(tmp_path / "ev" / "logs" / "g0_t0.npz")  # passes 0 rad at 0.7 s
    log(-0.8, "clean").save(tmp_path / "ev" / "logs" / "g0_t1.npz")
    log(0.2, "clean").save(tmp_path / "ev" / "logs" / "g1_t2.npz")
    out = run_example("joint_extremes.py", str(tmp_path / "ev"), "--trials", "2", cwd=tmp_path)
    assert "2 trials, joint 4 largest +0.60 rad; 1 above -0.35 rad" in out  # g1_t2 is trial 2: left out
    assert "g0_t0: largest +0.60 rad, ended budget, past 0 rad at 0.7 s" in out and "g0_t1" not in out


def test_joint_limit_replay_lists_and_repeats_a_trial(tmp_path):
    """A 1.5 s operator trial on the whiteboard: --near lists it when the distance is generous and
    not when it is tiny; --trial plays it again bit for bit, with the position limit's option on
    and off and with the velocity limit's on (the operator keeps its joints far from their limits
    there), and prints each joint's clearance and highest speed; after an edit of the task file it
    still repeats the trial, from the settings the evaluation recorded, and a flag for the replay
    wins over a recorded setting."""
    ev = tmp_path / "ev"
    text = (ROOT / "tasks" / "whiteboard.yaml").read_text()
    task = tmp_path / "whiteboard.yaml"
    task.write_text(text)
    res = subprocess.run([sys.executable, "-m", "scp_wbc.cli", "eval", "--task", str(task), "--method", "expert",
                          "--closed-loop", "--groups", "1", "--trials", "1", "--time-budget", "1.5", "--latency",
                          "0.05", "--save-logs", "--no-progress", "--out", str(ev)],
                         capture_output=True, text=True, timeout=300, cwd=ROOT, env={**ENV, "MUJOCO_GL": "egl"})
    assert res.returncode == 0, res.stderr[-3000:]
    out = run_example("joint_limit_replay.py", str(ev), "--near", "5.0", cwd=ROOT)
    assert "1 trials, 1 within 5 rad" in out and "g0_t0: joint" in out
    out = run_example("joint_limit_replay.py", str(ev), "--near", "0.01", cwd=ROOT)
    assert "1 trials, 0 within 0.01 rad" in out and "g0_t0" not in out
    for option, flag, expect in (("--external-torque", "on", ("True", "False")),
                                 ("--external-torque", "off", ("False", "False")),
                                 ("--velocity-external-torque", "on", ("True", "True"))):
        out = run_example("joint_limit_replay.py", str(ev), "--trial", "0", "0", option, flag, cwd=ROOT)
        assert re.search(r"trial 0, external_torque (\w+), velocity_external_torque (\w+):", out).groups() == expect
        assert "unsafe events: none" in out
        assert "repeated bit for bit" in out, out
        clearance = [float(c) for c in re.search(r"per joint\): (.*)", out).group(1).split()]
        assert len(clearance) == 7 and min(clearance) > 0.0
        speed = [float(c) for c in re.search(r"v_max \(per joint\): (.*)", out).group(1).split()]
        assert len(speed) == 7 and 0.0 < max(speed) <= 0.96
    task.write_text(text.replace("posture: {weight: 0.001,", "posture: {weight: 0.01,"))
    out = run_example("joint_limit_replay.py", str(ev), "--trial", "0", "0", cwd=ROOT)
    assert "repeated bit for bit" in out and "left at today's value" not in out, out
    # the task file now turns the position limit's option off: the replay runs (and prints) the
    # recorded value, and a flag for the replay wins over the record
    edited = text.replace("  posture: {weight: 0.001, kp: 25.0}\n",
                          "  posture: {weight: 0.001, kp: 25.0}\n  limits: {external_torque: false}\n")
    assert edited != text
    task.write_text(edited)
    out = run_example("joint_limit_replay.py", str(ev), "--trial", "0", "0", cwd=ROOT)
    assert re.search(r"trial 0, external_torque (\w+),", out).group(1) == "True", out
    assert "repeated bit for bit" in out, out
    out = run_example("joint_limit_replay.py", str(ev), "--trial", "0", "0", "--external-torque", "off", cwd=ROOT)
    assert re.search(r"trial 0, external_torque (\w+),", out).group(1) == "False", out


def test_numerics_paths_runs_each_row_on_its_code_paths():
    """Six rows, each in its own process: the first differs from itself by nothing, and the
    portable row runs every library on its AVX2 path with oneDNN off."""
    out = run_example("numerics_paths.py", "--ticks", "600", "--checkpoint", "", cwd=ROOT)
    rows = [line for line in out.splitlines() if line.startswith(("native", "OpenBLAS", "numpy", "torch", "portable"))]
    assert len(rows) == 6, out
    native = rows[0].split()
    assert native[-3:] == ["0", "--", "same"], rows[0]
    portable = rows[-1].split("numerics portable)")[1].split()
    assert portable[:5] == ["Haswell", "proxsuite_pywrap_avx2", "AVX2", "off", "off"], rows[-1]
    assert portable[-2] == "--" and float(portable[-3]) >= 0.0


def test_tangential_lag_measures_the_lag_in_the_tool_plane(tmp_path):
    """A log whose reference runs 4 mm ahead of the tool along x and 9 mm above it (along the tool
    axis, which does not count) while in contact, 50 mm ahead while not: median 4 mm."""
    from scp_wbc.eval.log import RunLog

    T, n = 100, 7
    z = np.zeros(T)
    contact = np.arange(T) < 60
    tool = np.zeros((T, 3))
    ref = tool + np.where(contact[:, None], [0.004, 0.0, 0.009], [0.05, 0.0, 0.0])
    RunLog(time=np.arange(T) / 120, q=np.zeros((T, n)), dq=np.zeros((T, n)), tau=np.zeros((T, n)), tool_pos=tool,
           tool_quat=np.tile([1.0, 0, 0, 0], (T, 1)), force_est=z, force_gt=z, in_contact=contact,
           contact_cmd=contact, stroke_id=-np.ones(T, np.int32), stains_remaining=np.zeros(T, np.int32),
           surface_distance=z, ori_error=z, events=[], meta={}, ref_pos=ref,
           ref_quat=np.tile([1.0, 0, 0, 0], (T, 1))).save(tmp_path / "ev" / "logs" / "g0_t0.npz")
    out = run_example("tangential_lag.py", str(tmp_path / "ev"), cwd=tmp_path)
    assert "1 logs, tool off its reference in contact: median 4.00 mm, p95 4.00 mm" in out


def test_proprio_sensitivity_moves_the_surface_as_eval_does_and_parts_pose_from_joints(tmp_path, tiny_config):
    """The example's rigid motion takes the whiteboard to the pose ``eval`` moves it to; a policy
    blind to the joints moves 0 under the joint motion, one blind to the tool pose 0 under the pose
    motion, and the offset moves the recorded tool by as much (a large motion: the untrained policy
    barely reacts to a small one)."""
    import importlib.util

    from scp_wbc.data.synthetic import write_synthetic_dataset
    from scp_wbc.eval.runner import Disturbances, displaced_task
    from scp_wbc.policy.train import train
    from scp_wbc.sim.surfaces import pose_matrix
    from scp_wbc.sim.task import load_task

    spec = importlib.util.spec_from_file_location("proprio_sensitivity", ROOT / "examples" / "proprio_sensitivity.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    task = load_task("whiteboard")
    moved = displaced_task(task, Disturbances(surface_offset=0.005, surface_tilt_deg=2.0))
    before = pose_matrix(task.surface.pose.xyz, task.surface.pose.rpy_deg)
    after = pose_matrix(moved.surface.pose.xyz, moved.surface.pose.rpy_deg)
    np.testing.assert_allclose(mod.surface_motion(task, 0.005, 2.0) @ before, after, atol=1e-9)
    # the motion is rigid and turns the surface's normal by the tilt
    motion = mod.surface_motion(task, 0.005, 2.0)
    np.testing.assert_allclose(motion[:3, :3] @ motion[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.degrees(np.arccos(np.clip(motion[:3, :3] @ before[:3, 2] @ before[:3, 2], -1, 1))) == pytest.approx(2.0)

    data = tmp_path / "d.zarr"
    write_synthetic_dataset(data, 3, seed=2, image_size=(16, 16), duration=2.0)
    paths = {}
    for name, keys in (("pose", "[tool_pos,tool_rot6d]"), ("joints", "[joint_pos]")):
        paths[name] = tmp_path / f"{name}.pt"
        cfg = tiny_config("train.steps=2", "train.warmup_steps=1", "diffusion.inference_steps=4", f"encoder.proprio={keys}")
        train(data, cfg, paths[name], progress=False)
    out = run_example("proprio_sensitivity.py", str(data), str(paths["pose"]), str(paths["joints"]), "--task",
                      "whiteboard", "--samples", "8", "--offset-mm", "100", "--tilt-deg", "30", cwd=tmp_path)
    blocks = out.split(f"{paths['joints']}: 8 samples")
    pose_rows, joint_rows = blocks[0].splitlines()[-3:], blocks[1].strip().splitlines()
    assert "offset 100 mm (tool moves 100.0 mm)" in pose_rows[0], out
    for row in pose_rows:
        assert "joints 0.00 / +0.00" in row and float(re.search(r"pose ([0-9.]+)", row).group(1)) > 0.0, out
    for row in joint_rows:
        assert "pose 0.00 / +0.00" in row and "tool moves" not in row, out
        assert float(re.search(r"joints ([0-9.]+)", row).group(1)) > 0.0, out
