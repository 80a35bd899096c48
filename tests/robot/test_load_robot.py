"""Robot loading: names, YAML paths, bare URDFs, limits, tool frame and bad input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from scp_wbc.config import ConfigError
from scp_wbc.robot import RobotConfigError, UrdfError, load_robot

ROOT = Path(__file__).resolve().parents[2]


def test_iiwa14_published_figures():
    r = load_robot("iiwa14")
    assert r.n == 7
    assert r.joint_names == [f"joint_{i}" for i in range(1, 8)]
    np.testing.assert_allclose(np.degrees(r.q_max), [170, 120, 170, 120, 170, 120, 175], atol=1e-6)
    np.testing.assert_allclose(r.q_min, -r.q_max)
    np.testing.assert_allclose(r.v_max, [1.4835, 1.4835, 1.7453, 1.3090, 2.2689, 2.3562, 2.3562], atol=1e-4)
    np.testing.assert_allclose(r.tau_max, [320, 320, 176, 176, 110, 40, 40])
    # stretched arm: flange at d1 + d3 + d5 + d7 = 0.36 + 0.42 + 0.40 + 0.126 above the base
    p = r.frame_pose(np.zeros(7), "flange")[:3, 3]
    np.testing.assert_allclose(p, [0, 0, 1.306], atol=1e-9)
    # moving links' masses (link_0 is fixed to the base): 5.76 + 6.35 + 3.5*3 + 1.8 + 1.2
    assert math.isclose(sum(i.mass for i in r.model.inertias), 30.61, rel_tol=1e-9)


def test_panda_from_example_robot_data_locks_fingers():
    r = load_robot("panda")
    assert r.n == 7 and r.joint_names[0] == "panda_joint1"
    assert "panda_finger_joint1" not in [r.model.names[i] for i in range(r.model.njoints)]
    text = r.urdf_path.read_text()
    assert "package://" not in text and ".dae" not in text


def test_tool_frame_offset_and_mass():
    r = load_robot("iiwa14")
    q = r.q_home
    flange = r.frame_pose(q, "flange")
    T = np.eye(4)
    T[2, 3] = 0.1
    g0 = r.gravity(q)
    r.set_tool(T, mass=1.0, com=(0, 0, 0.05))
    np.testing.assert_allclose(r.frame_pose(q), flange @ T, atol=1e-12)
    assert np.linalg.norm(r.gravity(q) - g0) > 1.0
    r.set_tool(T, mass=0.0)  # replacing the tool removes its mass again
    np.testing.assert_allclose(r.gravity(q), g0, atol=1e-9)


def test_jacobian_matches_finite_differences():
    r = load_robot("iiwa14")
    q = r.q_home + 0.1
    J = r.frame_jacobian(q)
    T0 = r.frame_pose(q)
    eps = 1e-7
    for k in range(r.n):
        dq = np.zeros(r.n)
        dq[k] = eps
        T1 = r.frame_pose(q + dq)
        v = (T1[:3, 3] - T0[:3, 3]) / eps
        w = pin.log3(T1[:3, :3] @ T0[:3, :3].T) / eps
        np.testing.assert_allclose(J[:3, k], v, atol=1e-5)
        np.testing.assert_allclose(J[3:, k], w, atol=1e-5)


def test_base_pose_is_baked_into_the_model(tmp_path):
    text = (ROOT / "robots/iiwa14.yaml").read_text().replace(
        "base: {xyz: [0.0, 0.0, 0.0], rpy_deg: [0.0, 0.0, 0.0]}", "base: {xyz: [0.5, 0.0, 0.2], rpy_deg: [0.0, 0.0, 90.0]}")
    text = text.replace("urdf: iiwa14/iiwa14.urdf", f"urdf: {ROOT / 'robots/iiwa14/iiwa14.urdf'}")
    y = tmp_path / "moved.yaml"
    y.write_text(text)
    r = load_robot(y)
    np.testing.assert_allclose(r.frame_pose(np.zeros(7), "flange")[:3, 3], [0.5, 0, 1.506], atol=1e-9)


def test_bare_urdf_needs_ee_frame_and_accepts_one():
    urdf = ROOT / "robots/iiwa14/iiwa14.urdf"
    with pytest.raises(RobotConfigError, match="end-effector frame"):
        load_robot(urdf)
    r = load_robot(urdf, ee_frame="flange")
    assert r.n == 7


def test_missing_urdf(tmp_path):
    with pytest.raises(UrdfError, match="not found"):
        load_robot(tmp_path / "nope.urdf", ee_frame="flange")
    y = tmp_path / "r.yaml"
    y.write_text("urdf: missing.urdf\nflange_frame: flange\n")
    with pytest.raises(RobotConfigError, match="URDF not found"):
        load_robot(y)


def test_broken_urdf(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(UrdfError, match="not a valid URDF"):
        load_robot(bad, ee_frame="a")


def test_missing_end_effector_frame():
    with pytest.raises(RobotConfigError, match="no frame 'hand'"):
        load_robot("iiwa14", ee_frame="hand")


def test_unknown_key_names_file_and_key(tmp_path):
    y = tmp_path / "r.yaml"
    y.write_text(f"urdf: {ROOT / 'robots/iiwa14/iiwa14.urdf'}\nflange_frame: flange\nflange_frme: x\n")
    with pytest.raises(ConfigError, match=r"r\.yaml: key 'flange_frme': unknown key"):
        load_robot(y)


def test_joint_count_mismatch(tmp_path):
    y = tmp_path / "r.yaml"
    y.write_text(f"urdf: {ROOT / 'robots/iiwa14/iiwa14.urdf'}\nflange_frame: flange\n"
                 "joints: [joint_1, joint_2, joint_3, joint_4, joint_5, joint_6]\n")
    with pytest.raises(RobotConfigError, match="joint_7"):
        load_robot(y)
    y.write_text(f"urdf: {ROOT / 'robots/iiwa14/iiwa14.urdf'}\nflange_frame: flange\ndamping: [0.5, 0.5]\n")
    with pytest.raises(RobotConfigError, match="expected 7 values"):
        load_robot(y)


def test_unknown_robot_name_lists_known():
    with pytest.raises(ConfigError, match="iiwa14"):
        load_robot("no_such_robot")
