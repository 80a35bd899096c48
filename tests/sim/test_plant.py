"""MuJoCo plant vs the controller's Pinocchio model; actuators, contact, cameras, disturbances."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from sim_helpers import ik, press, tool_target_on_surface

from scp_wbc.robot import load_robot
from scp_wbc.sim.plant import Plant, PlantMismatch
from scp_wbc.sim.task import load_task


@pytest.fixture(scope="module")
def whiteboard():
    return load_task("whiteboard")


def _robot_root(plant) -> int:
    m = plant.model
    return next(b for b in range(1, m.nbody) if m.body_parentid[b] == 0 and m.body(b).name != "surface")


@pytest.mark.parametrize("name", ["iiwa14", "panda"])
def test_fk_mass_and_gravity_agree_with_pinocchio(name, whiteboard):
    import mujoco

    robot = load_robot(name)
    plant = Plant(robot, whiteboard)
    m, d = plant.model, plant.data
    rng = np.random.default_rng(7)
    bodies = [m.body(b).name for b in range(1, m.nbody) if robot.model.existFrame(m.body(b).name)]
    assert robot.flange_frame in bodies and len(bodies) >= 8
    for _ in range(20):
        q = robot.random_configuration(rng)
        plant.reset(q)
        for b in bodies:
            T = robot.frame_pose(q, b)
            np.testing.assert_allclose(d.body(b).xpos, T[:3, 3], atol=1e-9, err_msg=b)
            np.testing.assert_allclose(d.body(b).xmat.reshape(3, 3), T[:3, :3], atol=1e-9, err_msg=b)
        np.testing.assert_allclose(plant.tool_pose(), robot.frame_pose(q), atol=1e-9)
        # gravity torques at zero velocity (tool included in both)
        np.testing.assert_allclose(d.qfrc_bias[plant._vadr], robot.gravity(q), atol=1e-8)
    total_pin = sum(robot.model.inertias[j].mass for j in range(robot.model.njoints))
    assert m.body_subtreemass[_robot_root(plant)] == pytest.approx(total_pin, abs=1e-9)
    # joint-space inertia matches too (armature shared by both models)
    q = robot.random_configuration(rng)
    plant.reset(q)
    M = np.zeros((m.nv, m.nv))
    if hasattr(d, "qM"):  # MuJoCo 3
        mujoco.mj_fullM(m, M, d.qM)
    else:  # MuJoCo >= 4
        mujoco.mj_fullM(m, d, M)
    idx = plant._vadr
    Mp = pin.crba(robot.model, robot.data, q)
    Mp = np.triu(Mp) + np.triu(Mp, 1).T
    np.testing.assert_allclose(M[np.ix_(idx, idx)], Mp, atol=1e-8)


def test_mismatch_changes_the_plant_only(iiwa, whiteboard):
    nominal = Plant(iiwa, whiteboard)
    mass_nominal = nominal.model.body_subtreemass[_robot_root(nominal)]
    arm_mass = sum(nominal.model.body(nominal.model.jnt_bodyid[nominal.model.joint(j).id]).mass[0]
                   for j in iiwa.joint_names)
    g_nominal = iiwa.gravity(iiwa.q_home)
    plant = Plant(iiwa, whiteboard, mismatch=PlantMismatch(mass_scale=1.05, extra_tool_mass=0.2))
    mass = plant.model.body_subtreemass[_robot_root(plant)]
    assert mass - mass_nominal == pytest.approx(0.05 * arm_mass + 0.2, rel=1e-9)
    np.testing.assert_allclose(iiwa.gravity(iiwa.q_home), g_nominal)  # controller model untouched
    plant.reset(iiwa.q_home)
    assert np.abs(plant.data.qfrc_bias[plant._vadr] - g_nominal).max() > 0.5


def test_actuators_clip_to_effort_limits_and_measure_with_seeded_noise(iiwa, whiteboard):
    plant = Plant(iiwa, whiteboard, torque_noise_std=0.5, seed=3)
    plant.reset(iiwa.q_home)
    sign = np.array([1, -1, 1, -1, 1, -1, 1.0])
    plant.step(10 * iiwa.tau_max * sign)
    np.testing.assert_allclose(plant.applied_torque, iiwa.tau_max * sign)
    plant.step(0.5 * iiwa.tau_max * sign)
    np.testing.assert_allclose(plant.applied_torque, 0.5 * iiwa.tau_max * sign)
    a = plant.measured_torque()
    other = Plant(iiwa, whiteboard, torque_noise_std=0.5, seed=3)
    other.reset(iiwa.q_home)
    other.step(10 * iiwa.tau_max * sign)
    other.step(0.5 * iiwa.tau_max * sign)
    np.testing.assert_allclose(other.measured_torque(), a)
    assert 0.05 < np.std(a - plant.applied_torque) < 2.0


def test_external_wrench_maps_through_the_tool_jacobian(iiwa, whiteboard):
    import mujoco

    plant = Plant(iiwa, whiteboard)
    q = iiwa.q_home
    plant.reset(q)
    F = np.array([3.0, -20.0, 7.0])
    M = np.array([0.5, 0.0, -1.0])
    plant.apply_external_wrench(F, M)
    mujoco.mj_forward(plant.model, plant.data)
    d = plant.data
    ext = (d.qfrc_smooth - d.qfrc_actuator - d.qfrc_passive + d.qfrc_bias)[plant._vadr]
    J = iiwa.frame_jacobian(q)
    np.testing.assert_allclose(ext, J.T @ np.concatenate([F, M]), atol=1e-9)
    plant.clear_external_wrench()
    mujoco.mj_forward(plant.model, plant.data)
    assert np.abs(plant.data.xfrc_applied).max() == 0.0


def test_sponge_compresses_5_to_15_mm_for_the_contact_force_range(iiwa, whiteboard):
    from scp_wbc.sim.tools import sponge_force

    plant = Plant(iiwa, whiteboard)
    surf = plant.surface
    target = tool_target_on_surface(surf, 0.02, -0.05, 0.01)
    q0 = ik(iiwa, target, iiwa.q_home)
    results = []
    for force in (5.0, 15.0, 30.0):
        plant.reset(q0)
        states = press(plant, target, force, 1.5)
        fn = np.array([s.force_normal for s in states[-30:]])  # last 0.3 s
        _, _, dist = surf.project(plant.tool_pose()[:3, 3])
        results.append((force, fn.mean(), fn.std(), -dist))
        assert states[-1].in_contact and states[-1].ends_touching == (True, True)
        assert not states[-1].non_tool_contact
        assert np.isfinite(plant.q).all() and np.abs(plant.dq).max() < 0.05
        # the contact force is the foam's force at the pad's compression
        assert fn.mean() == pytest.approx(float(sponge_force(whiteboard.tool.sponge, plant.compression()[0])), rel=0.1)
    for force, mean, std, compression in results:
        assert mean == pytest.approx(force, rel=0.08)  # ground truth matches the applied push
        assert std < 0.05 * force  # steady contact, no chatter
    comp = np.array([r[3] for r in results])
    assert 0.003 <= comp[0] <= 0.006  # ~5 N at 4-5 mm
    assert 0.0135 <= comp[-1] <= 0.0165  # ~30 N at 15 mm
    assert np.all(np.diff(comp) > 0.003)


def test_squeegee_ends_touch_only_when_aligned():
    robot = load_robot("iiwa14")
    task = load_task("windscreen")
    plant = Plant(robot, task)
    surf = plant.surface
    target = tool_target_on_surface(surf, 0.0, 0.0, 0.01)
    q0 = ik(robot, target, robot.q_home)
    plant.reset(q0)
    states = press(plant, target, 15.0, 2.0)
    assert states[-1].uniform and states[-1].force_normal == pytest.approx(15.0, rel=0.1)
    assert np.std([s.force_normal for s in states[-30:]]) < 1.5
    # roll the blade about the tool y-axis: one end lifts off
    c, s = np.cos(np.radians(12)), np.sin(np.radians(12))
    tilted = target.copy()
    tilted[:3, :3] = target[:3, :3] @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    q1 = ik(robot, tilted, q0)
    plant.reset(q1)
    states = press(plant, tilted, 15.0, 1.5)
    last = states[-1]
    assert last.in_contact and not last.uniform and sum(last.ends_touching) == 1


def test_a_tighter_framing_brings_the_fixed_cameras_closer_and_shows_stains_larger(iiwa, whiteboard):
    import copy

    from scp_wbc.sim.cameras import camera_views

    views, stain_px, seen = {}, {}, {}
    for framing in (1.1, 0.75):
        task = copy.deepcopy(whiteboard)
        task.cameras.framing = framing
        plant = Plant(iiwa, task, render_size=(96, 96))
        plant.reset(ik(iiwa, tool_target_on_surface(plant.surface, 0.0, -0.1, 0.08), iiwa.q_home))
        c = plant.surface.point(0.0, 0.0)
        views[framing] = {cam: float(np.linalg.norm(plant.data.cam(cam).xpos - c)) for cam in ("front", "side", "wrist")}
        before = plant.render("front").astype(int)
        tex = plant.base_texture()
        X, Y = plant.texture_pixel_coords()
        tex[(np.abs(X - 0.05) < 0.02) & (np.abs(Y - 0.12) < 0.02)] = (200, 0, 0)   # a 4 cm square
        plant.set_stain_texture(tex)
        stained = plant.render("front")
        stain_px[framing] = int((np.abs(stained.astype(int) - before).sum(-1) > 30).sum())
        seen[framing] = {v.camera: v for v in camera_views(plant, plant.q, 0.005)}
        assert np.array_equal(plant.render("front"), stained)  # the stained texture is back
        plant.close()
    for cam in ("front", "side"):
        assert views[0.75][cam] == pytest.approx(views[1.1][cam] * 0.75 / 1.1, rel=1e-6)
    assert views[0.75]["wrist"] == pytest.approx(views[1.1]["wrist"], abs=1e-9)
    # the same stain covers about (1.1 / 0.75)^2 = 2.15 times the pixels
    assert stain_px[1.1] > 5 and stain_px[0.75] > 1.6 * stain_px[1.1]
    # the view report sees the same: cells 1.1 / 0.75 times wider, the surface on more of the image
    for cam in ("front", "side"):
        assert seen[0.75][cam].px_per_cell == pytest.approx(seen[1.1][cam].px_per_cell * 1.1 / 0.75, rel=0.05)
        assert seen[0.75][cam].surface_fraction > 1.6 * seen[1.1][cam].surface_fraction > 0.05
    assert seen[1.1]["wrist"].px_per_cell == pytest.approx(seen[0.75]["wrist"].px_per_cell)


def test_cameras_render_non_constant_images_and_show_stains(iiwa, whiteboard):
    plant = Plant(iiwa, whiteboard, render_size=(64, 80))
    q = ik(iiwa, tool_target_on_surface(plant.surface, 0.0, 0.1, 0.08), iiwa.q_home)
    plant.reset(q)
    imgs = {}
    for cam in ("wrist", "front", "side"):
        img = plant.render(cam)
        assert img.shape == (64, 80, 3) and img.dtype == np.uint8
        assert img.std() > 5.0
        imgs[cam] = img
    assert not np.array_equal(imgs["front"], imgs["side"])
    with pytest.raises(ValueError, match="camera"):
        plant.render("top")
    tex = plant.base_texture()
    X, Y = plant.texture_pixel_coords()
    tex[(np.abs(X) < 0.15) & (np.abs(Y - 0.1) < 0.2)] = (200, 0, 0)
    plant.set_stain_texture(tex)
    after = plant.render("front").astype(int)
    red_gain = (after[..., 0] - after[..., 1]).mean() - (imgs["front"][..., 0].astype(int) - imgs["front"][..., 1]).mean()
    assert red_gain > 5.0
    with pytest.raises(ValueError, match="uint8"):
        plant.set_stain_texture(np.zeros((3, 3, 3), np.uint8))
    plant.close()


@pytest.mark.parametrize("name", ["freeform", "windscreen"])
def test_collision_height_field_matches_the_surface(iiwa, name):
    """Rays cast along -n onto the MuJoCo hfield hit the analytic surface (rows/columns not swapped)."""
    import mujoco

    plant = Plant(iiwa, load_task(name))
    surf, m, d = plant.surface, plant.model, plant.data
    gid = m.geom("surface_collision").id
    rng = np.random.default_rng(5)
    a, b = surf.size
    geomid = np.array([-1], dtype=np.int32)
    for x, y in zip(rng.uniform(-0.4 * a, 0.4 * a, 40), rng.uniform(-0.4 * b, 0.4 * b, 40)):
        p = surf.point(x, y)
        n = surf.normal(x, y)
        start = p + 0.1 * n
        groups = np.array([0, 0, 0, 1, 0, 0], np.uint8)  # the collision geom's group only
        dist = mujoco.mj_ray(m, d, start, -n, groups, 1, -1, geomid)
        assert geomid[0] == gid
        # piecewise-linear hfield on a 1 cm grid: sub-millimetre agreement
        assert dist == pytest.approx(0.1, abs=5e-4)


def test_robot_link_touching_the_surface_is_reported(iiwa):
    task = load_task("whiteboard")
    task.surface.pose.xyz = (0.3, 0.0, 0.6)  # a board through the arm at its home pose
    task.surface.size = (0.8, 0.8)
    plant = Plant(iiwa, task)
    plant.reset(iiwa.q_home)
    plant.step(iiwa.gravity(iiwa.q_home))
    state = plant.contact()
    assert state.non_tool_contact
    far = Plant(iiwa, load_task("whiteboard"))
    far.reset(iiwa.q_home)
    far.step(iiwa.gravity(iiwa.q_home))
    assert not far.contact().non_tool_contact


@pytest.mark.parametrize("name", ["whiteboard", "windscreen"])
def test_sliding_contact_stays_closed_and_uniform(iiwa, name):
    """Wiping strokes at 1 kHz: the contact neither chatters open nor blows up."""
    from scp_wbc.robot.ik import solve_pose_ik, surface_tool_pose
    from scp_wbc.sim.contact import press_torque

    task = load_task(name)
    plant = Plant(iiwa, task)
    surf = plant.surface
    plant.reset(solve_pose_ik(iiwa, surface_tool_pose(surf, -0.05, 0.0, 0.0), iiwa.q_home).q)
    forces, uniform = [], []
    for k in range(3000):
        t = k * plant.dt
        target = surface_tool_pose(surf, -0.05 + 0.05 * np.sin(0.8 * t), 0.1 * np.sin(1.3 * t), 0.0)
        plant.step(press_torque(iiwa, plant.q, plant.dq, target, 10.0))
        if k >= 1000 and k % 5 == 0:
            state = plant.contact()
            forces.append(state.force_normal)
            uniform.append(state.uniform)
    forces = np.array(forces)
    assert forces.min() > 2.0 and forces.max() < 25.0
    assert abs(forces.mean() - 10.0) < 3.0  # the simple press law is not a force controller
    assert np.mean(uniform) > 0.9
    assert np.abs(plant.dq).max() < 1.0


def test_a_users_cad_mesh_becomes_the_collision_surface(iiwa, tmp_path):
    """An OBJ in millimetres, placed by a pose, is what the tool touches."""
    import mujoco
    import yaml

    from scp_wbc.paths import tasks_dir
    from scp_wbc.sim.surfaces import surface_from_dict, write_obj

    ref = surface_from_dict({"type": "bumps", "size": [0.3, 0.36]})
    V, F = ref.mesh(0.005)
    write_obj(tmp_path / "part.obj", V * 1000.0, F)
    data = yaml.safe_load((tasks_dir() / "freeform.yaml").read_text())
    data["surface"] = {"type": "mesh", "path": "part.obj", "params": {"scale": 0.001},
                       "pose": {"xyz": [0.6, 0.0, 0.18], "rpy_deg": [0.0, 0.0, 90.0]}}
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump(data))
    task = load_task(tmp_path / "mine.yaml")
    plant = Plant(iiwa, task)
    surf, m, d = plant.surface, plant.model, plant.data
    ref.pose = surf.pose
    groups = np.array([0, 0, 0, 1, 0, 0], np.uint8)
    geomid = np.array([-1], dtype=np.int32)
    for x, y in [(0.0, 0.0), (0.1, -0.12), (-0.12, 0.1), (-0.08, -0.1)]:
        p, n = ref.point(x, y), ref.normal(x, y)
        dist = mujoco.mj_ray(m, d, p + 0.1 * n, -n, groups, 1, -1, geomid)
        assert geomid[0] == m.geom("surface_collision").id
        assert dist == pytest.approx(0.1, abs=1e-3)
    assert plant.render("side").std() > 5.0


def test_surface_visibility_counts_what_the_arm_hides_and_restores_the_model(iiwa, whiteboard):
    from scp_wbc.sim.cameras import surface_visibility

    plant = Plant(iiwa, whiteboard, render_size=(64, 64))
    qs = np.array([ik(iiwa, tool_target_on_surface(plant.surface, x, y, 0.08), iiwa.q_home)
                   for x, y in ((0.0, 0.1), (0.1, -0.1))])
    plant.reset(qs[1])
    drawn = {c: plant.render(c) for c in plant.camera_names}
    rgba = plant.model.geom_rgba.copy()
    share = surface_visibility(plant, qs)
    assert set(share) == {"wrist", "front", "side"}
    for v in share.values():
        assert v.shape == (2,) and np.all((v > 0.0) & (v <= 1.0))
    # at the first configuration the arm stands between the front camera and the board, not
    # between the side camera and it; the wrist camera never sees past its own tool
    assert share["front"][0] < 0.75 < 0.9 < share["side"][0]
    assert np.all(share["wrist"] < 0.95)
    # the robot is drawn again: same colours, same images at the last configuration
    assert np.array_equal(plant.model.geom_rgba, rgba)
    assert all(np.array_equal(plant.render(c), drawn[c]) for c in plant.camera_names)
    plant.close()
