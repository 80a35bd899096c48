"""``scp-wbc robots`` / ``scp-wbc tasks``: listing, checks, exit codes and bad input."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

from scp_wbc.cli import main  # noqa: E402

TWO_LINK = """<?xml version="1.0"?>
<robot name="twolink">
  <link name="base"/>
  <link name="l1">
    <inertial><origin xyz="0 0 0.1"/><mass value="{m1}"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="l2">
    <inertial><origin xyz="0 0 0.1"/><mass value="{m2}"/><inertia ixx="{i2}" iyy="{i2}" izz="{i2}" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" velocity="2" effort="50"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" velocity="2" effort="50"/></joint>
  <joint name="tipj" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="0 0 0.25"/></joint>
</robot>
"""


def run(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_robots_lists_configs_with_descriptions(capsys):
    rc, out, _ = run(capsys, "robots")
    assert rc == 0
    lines = {line.split()[0]: line for line in out.strip().splitlines()}
    assert "iiwa14" in lines and "panda" in lines
    assert "KUKA" in lines["iiwa14"] and "Panda" in lines["panda"]


def test_tasks_lists_task_files(capsys):
    rc, out, _ = run(capsys, "tasks")
    assert rc == 0
    names = [line.split()[0] for line in out.strip().splitlines()]
    assert {"whiteboard", "freeform", "windscreen"} <= set(names)


def test_robots_check_panda_passes(capsys):
    rc, out, _ = run(capsys, "robots", "check", "robots/panda.yaml", "--samples", "3", "--no-tasks")
    assert rc == 0, out
    for key in ("frames", "limits", "fk", "mass", "gravity"):
        assert f"PASS  {key}:" in out
    assert "FAIL" not in out
    assert "working range" not in out  # the Panda's file narrows nothing


def test_robots_check_iiwa_shows_its_working_range(capsys):
    rc, out, _ = run(capsys, "robots", "check", "iiwa14", "--samples", "2", "--no-tasks")
    assert rc == 0, out
    assert "working range joint_4 [-2.09, -0.25] rad" in out


def test_robots_check_bare_urdf(tmp_path, capsys):
    urdf = tmp_path / "twolink.urdf"
    urdf.write_text(TWO_LINK.format(m1=1.0, m2=0.5, i2=0.005))
    rc, out, _ = run(capsys, "robots", "check", str(urdf), "--ee-frame", "tip", "--samples", "3", "--no-tasks")
    assert rc == 0, out
    assert "Pinocchio 1.5000 kg, MuJoCo 1.5000 kg" in out


def test_robots_check_reports_a_link_mujoco_cannot_simulate(tmp_path, capsys):
    # a massless moving link: Pinocchio accepts it, MuJoCo does not -> FAIL line, exit 1
    urdf = tmp_path / "massless.urdf"
    urdf.write_text(TWO_LINK.format(m1=1.0, m2=0.0, i2=0.0))
    rc, out, _ = run(capsys, "robots", "check", str(urdf), "--ee-frame", "tip", "--samples", "2", "--no-tasks")
    assert rc == 1, out
    assert "FAIL  mujoco:" in out
    assert out.strip().splitlines()[-1].startswith("FAIL")


def test_robots_check_includes_task_reachability(capsys):
    rc, out, _ = run(capsys, "robots", "check", "panda", "--samples", "2")
    assert "reach whiteboard:" in out and "reach windscreen:" in out
    assert rc == (1 if "FAIL  " in out else 0)


def _task_yaml(path: Path, x: float) -> Path:
    path.write_text(
        "name: probe\n"
        "surface: {type: plane, size: [0.2, 0.2], pose: {xyz: [" + str(x) + ", 0.0, 0.2], rpy_deg: [0, 0, 0]}}\n"
        "approach: {height: 0.05}\n")
    return path


def test_tasks_check_reachable_and_unreachable(tmp_path, capsys):
    near = _task_yaml(tmp_path / "near.yaml", 0.5)
    rc, out, _ = run(capsys, "tasks", "check", str(near), "--robot", "panda", "--grid", "2")
    assert rc == 0, out
    assert "surface points reached 4/4" in out
    # the camera report: one line per camera, the cell width in pixels from the framing
    widths = {}
    for framing in (1.1, 0.75):
        near.write_text(_task_yaml(near, 0.5).read_text() + f"cameras: {{framing: {framing}}}\n")
        rc, out, _ = run(capsys, "tasks", "check", str(near), "--robot", "panda", "--grid", "2")
        assert rc == 0, out
        lines = {c: next(line for line in out.splitlines() if f"camera {c}:" in line) for c in ("wrist", "front", "side")}
        widths[framing] = float(lines["front"].split("stain cell is ")[1].split(" px")[0])
    assert widths[0.75] == pytest.approx(widths[1.1] * 1.1 / 0.75, rel=0.05)
    rc, out, _ = run(capsys, "tasks", "check", str(near), "--robot", "panda", "--grid", "2", "--no-cameras")
    assert rc == 0 and "camera front" not in out
    far = _task_yaml(tmp_path / "far.yaml", 2.5)
    rc, out, _ = run(capsys, "tasks", "check", str(far), "--robot", "panda", "--grid", "2")
    assert rc == 1
    assert "approach pose NOT reached" in out and "unreachable local (x, y)" in out


@pytest.mark.parametrize("argv, needle", [
    (("robots", "check", "no_such_robot"), "unknown robot 'no_such_robot'"),
    (("robots", "check", "robots/iiwa14/iiwa14.urdf"), "--ee-frame"),
    (("robots", "check", "robots/iiwa14/iiwa14.urdf", "--ee-frame", "nope"), "no frame 'nope'"),
    (("tasks", "check", "no_such_task"), "unknown task 'no_such_task'"),
    (("tasks", "check", "whiteboard", "--robot", "no_such_robot"), "unknown robot"),
])
def test_bad_input_is_one_line_and_exit_2(argv, needle, capsys):
    rc, out, err = run(capsys, *argv)
    assert rc == 2
    assert needle in err
    assert len(err.strip().splitlines()) == 1


def test_task_with_unknown_key_names_the_key(tmp_path, capsys):
    bad = _task_yaml(tmp_path / "bad.yaml", 0.5)
    bad.write_text(bad.read_text() + "colour: red\n")
    rc, _, err = run(capsys, "tasks", "check", str(bad))
    assert rc == 2
    assert "colour" in err and "bad.yaml" in err


def test_bad_argument_value_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["robots", "check", "iiwa14", "--samples", "0"])
    assert exc.value.code == 2
    assert "positive integer" in capsys.readouterr().err


def test_robots_check_with_a_moved_base(tmp_path, capsys):
    from scp_wbc.paths import robots_dir

    yaml = tmp_path / "moved.yaml"
    yaml.write_text(f"urdf: {robots_dir() / 'iiwa14' / 'iiwa14.urdf'}\nflange_frame: flange\n"
                    "base: {xyz: [0.3, -0.2, 0.1], rpy_deg: [10, 0, 90]}\n")
    rc, out, _ = run(capsys, "robots", "check", str(yaml), "--samples", "3", "--no-tasks")
    assert rc == 0, out
    assert "PASS  fk:" in out and "PASS  gravity:" in out


def test_tasks_check_reports_what_the_arm_hides_over_demonstrations(tmp_path, capsys):
    import numpy as np

    from scp_wbc.data import ReplayBuffer, demos_schema
    from scp_wbc.data.synthetic import synthetic_episode, write_synthetic_dataset
    from scp_wbc.expert.episode import start_configuration
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.task import load_task

    # one short episode whose joints sweep from the whiteboard's start configuration
    ep = synthetic_episode(np.random.default_rng(0), duration=1.0, image_size=(16, 16), camera_names=("wrist",))
    q0 = start_configuration(load_robot("iiwa14"), load_task("whiteboard"))
    ep["low_dim"]["joint_pos"] = (q0 + 0.2 * ep["low_dim"]["joint_pos"]).astype(np.float32)
    attrs = {"task": "whiteboard", "robot": "iiwa14", "camera_names": ["wrist"], "image_size": [16, 16],
             "low_dim_hz": 120, "image_hz": 10}
    ReplayBuffer.create(tmp_path / "d.zarr", attrs, demos_schema(7, ("wrist",), (16, 16))).append_episode(**ep)
    rc, out, _ = run(capsys, "tasks", "check", "whiteboard", "--grid", "2", "--demos", str(tmp_path / "d.zarr"),
                     "--poses", "3")
    assert rc == 0, out
    lines = [line for line in out.splitlines() if "past the arm" in line]
    assert [line.split("camera ")[1].split(" past")[0] for line in lines] == ["wrist", "front", "side"]
    for line in lines:
        mean = float(line.split("sees ")[1].split(" %")[0])
        assert 0 < mean <= 100 and "over 3 demonstrated configurations" in line
    rc, _, err = run(capsys, "tasks", "check", "whiteboard", "--grid", "2", "--demos", str(tmp_path / "none.zarr"))
    assert rc == 2 and "no replay buffer" in err
    write_synthetic_dataset(tmp_path / "six.zarr", n_episodes=1, duration=1.0, image_size=(16, 16), n_joints=6)
    rc, _, err = run(capsys, "tasks", "check", "whiteboard", "--grid", "2", "--demos", str(tmp_path / "six.zarr"))
    assert rc == 2 and "does not fit robot 'iiwa14' (7 joints)" in err
