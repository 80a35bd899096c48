"""Pose IK (placo) cross-checked with mink on the MuJoCo model of the same URDF."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from scp_wbc.robot import load_robot  # noqa: E402
from scp_wbc.robot.check import qpos_indices  # noqa: E402
from scp_wbc.robot.ik import (IKError, MinkPoseIK, PoseIK, pose_error, reachable, solve_pose_ik,  # noqa: E402
                              surface_tool_pose)

TOOL = np.eye(4)
TOOL[:3, 3] = [0.0, 0.01, 0.09]
TOOL[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module", params=["iiwa14", "panda"])
def robot(request):
    r = load_robot(request.param)
    r.set_tool(TOOL, mass=0.3)
    return r


def random_targets(robot, rng, k):
    """Tool poses of random configurations around home (so they are reachable)."""
    out = []
    for _ in range(k):
        q = np.clip(robot.q_home + rng.uniform(-0.6, 0.6, robot.n), robot.q_min + 0.05, robot.q_max - 0.05)
        out.append(robot.frame_pose(q))
    return out


def test_placo_and_mink_reach_the_same_tool_pose(robot):
    peer = MinkPoseIK(robot)
    mj = peer.model
    data = mujoco.MjData(mj)
    idx = qpos_indices(mj, robot)
    ik = PoseIK(robot)
    rng = np.random.default_rng(3)
    for i, target in enumerate(random_targets(robot, rng, 5)):
        res = ik.solve(target, seed=i)
        assert res.success, (robot.name, i, res)
        assert robot.within_limits(res.q, 1e-9)
        # placo's answer seen by MuJoCo (the plant's engine)
        data.qpos[idx] = res.q
        mujoco.mj_kinematics(mj, data)
        T_mj = np.eye(4)
        T_mj[:3, :3] = data.site_xmat[mj.site(robot.tool_frame).id].reshape(3, 3)
        T_mj[:3, 3] = data.site_xpos[mj.site(robot.tool_frame).id]
        dp, da = pose_error(T_mj, target)
        assert dp < 1e-4 and da < 0.05
        # mink on the MuJoCo model, from the same start
        res_mink = peer.solve(target, robot.q_home)
        q_mink = res_mink.q
        assert np.all(q_mink >= robot.q_min - 1e-6) and np.all(q_mink <= robot.q_max + 1e-6)
        data.qpos[idx] = q_mink
        mujoco.mj_kinematics(mj, data)
        T_mink = np.eye(4)
        T_mink[:3, :3] = data.site_xmat[mj.site(robot.tool_frame).id].reshape(3, 3)
        T_mink[:3, 3] = data.site_xpos[mj.site(robot.tool_frame).id]
        dp, da = pose_error(T_mink, T_mj)
        assert dp < 1e-3 and da < 0.5, (robot.name, i, dp, da)
        # and pinocchio agrees with mink's answer
        dp, da = pose_error(robot.frame_pose(q_mink), robot.frame_pose(res.q))
        assert dp < 1e-3 and da < 0.5


def test_ik_respects_joint_limits_when_the_free_solution_violates_them(robot):
    # a target reached with joint 4 beyond a narrowed limit: IK must stay inside the limit
    q = robot.q_home.copy()
    target = robot.frame_pose(q)
    narrowed = load_robot(robot.name)
    narrowed.set_tool(TOOL)
    j = 3
    narrowed.q_max = narrowed.q_max.copy()
    narrowed.q_max[j] = q[j] - 0.3
    narrowed.q_min = np.minimum(narrowed.q_min, narrowed.q_max - 0.5)
    res = solve_pose_ik(narrowed, target, q0=np.clip(q, narrowed.q_min, narrowed.q_max))
    assert np.all(res.q <= narrowed.q_max + 1e-9) and np.all(res.q >= narrowed.q_min - 1e-9)
    if res.success:  # redundancy may find another way; the pose must then really be reached
        dp, da = pose_error(narrowed.frame_pose(res.q), target)
        assert dp < 1e-4


def test_unreachable_target_reports_failure(robot):
    target = np.eye(4)
    target[:3, 3] = [2.5, 0.0, 0.5]
    res = solve_pose_ik(robot, target, restarts=2)
    assert res.success is False
    assert res.pos_err > 0.5
    assert robot.within_limits(res.q, 1e-9)


def test_reachable_flags_each_pose(robot):
    rng = np.random.default_rng(5)
    good = random_targets(robot, rng, 2)
    far = np.eye(4)
    far[:3, 3] = [0.0, 3.0, 0.0]
    ok = reachable(robot, np.stack([good[0], far, good[1]]))
    assert ok.tolist() == [True, False, True]


def test_frame_argument_solves_for_the_flange(robot):
    q = np.clip(robot.q_home + 0.2, robot.q_min, robot.q_max)
    T = robot.frame_pose(q, robot.flange_frame)
    res = solve_pose_ik(robot, T, frame=robot.flange_frame)
    assert res.success
    dp, _ = pose_error(robot.frame_pose(res.q, robot.flange_frame), T)
    assert dp < 1e-4


def test_base_pose_is_respected(tmp_path):
    yaml = tmp_path / "moved.yaml"
    from scp_wbc.paths import robots_dir

    urdf = robots_dir() / "iiwa14" / "iiwa14.urdf"
    yaml.write_text(f"urdf: {urdf}\nflange_frame: flange\nbase: {{xyz: [0.3, -0.2, 0.1], rpy_deg: [0, 0, 90]}}\n"
                    "q_home: [0.0, 0.5, 0.0, -1.4, 0.0, 1.2, 0.0]\n")
    r = load_robot(yaml)
    target = r.frame_pose(r.q_home + 0.1)
    res = solve_pose_ik(r, target)
    assert res.success
    dp, da = pose_error(r.frame_pose(res.q), target)
    assert dp < 1e-4 and da < 0.05


@pytest.mark.parametrize("bad", [
    np.full((4, 4), np.nan),
    np.eye(3),
    np.diag([2.0, 1.0, 1.0, 1.0]),
])
def test_bad_targets_raise_clear_errors(bad):
    r = load_robot("iiwa14")
    with pytest.raises(IKError, match="IK target"):
        solve_pose_ik(r, bad)


def test_bad_q0_and_frame_raise():
    r = load_robot("iiwa14")
    with pytest.raises(IKError, match="q0"):
        solve_pose_ik(r, r.frame_pose(r.q_home), q0=np.zeros(3))
    with pytest.raises(IKError, match="frame"):
        solve_pose_ik(r, r.frame_pose(r.q_home), frame="no_such_frame")


def test_surface_tool_pose_points_tool_z_into_the_surface():
    class Flat:
        def frame(self, x, y):
            return np.eye(3)

        def point(self, x, y):
            return np.array([x, y, 0.2])

    T = surface_tool_pose(Flat(), 0.1, 0.0, height=0.05)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0.1, 0.0, 0.25], atol=1e-12)
    assert np.isclose(np.linalg.det(T[:3, :3]), 1.0)
    T = surface_tool_pose(Flat(), height=0.0, tilt_deg=30.0)
    assert np.isclose(np.degrees(np.arccos(-T[2, 2])), 30.0)


def test_ik_benchmark_figures():
    import argparse

    from scp_wbc.bench import ik as bench_ik

    figs = {f["figure"]: f for f in bench_ik.run(argparse.Namespace(robot="panda", targets=3, seed=1))}
    assert {"placo_solve_median", "mink_solve_median", "ratio"} <= set(figs)
    assert figs["placo_success"]["value"] == 1.0 and figs["mink_success"]["value"] == 1.0
    assert all(f["bench"] == "ik" and np.isfinite(f["value"]) for f in figs.values())
