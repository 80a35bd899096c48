"""Execution methods on hand-made intents (no simulation): what each one does with them."""

from __future__ import annotations

import numpy as np
import pytest

from scp_wbc import quaternion as qt
from scp_wbc.methods import Intents, MethodError, RobotState, make_method
from scp_wbc.methods.base import interpolate_waypoints

DT = 1e-3
Q_DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # tool z = world -z


def _state(p=(0.5, 0.0, 0.2)) -> RobotState:
    T = np.eye(4)
    T[:3, :3] = qt.quat_to_matrix(Q_DOWN)
    T[:3, 3] = p
    return RobotState(q=np.zeros(7), dq=np.zeros(7), tool_pose=T, tool_twist=np.zeros(6))


def _line_intents(t_obs=0.0, z=0.15, n=16, start=(0.5, 0.0), speed=0.1, jitter=0.0, seed=0) -> Intents:
    rng = np.random.default_rng(seed)
    times = t_obs + 0.1 * np.arange(1, n + 1)
    pos = np.zeros((n, 3))
    pos[:, 0] = start[0]
    pos[:, 1] = start[1] + speed * (times - t_obs)
    pos[:, 2] = z
    pos += jitter * rng.standard_normal(pos.shape)
    return Intents(times=times, positions=pos, quats=np.tile(Q_DOWN, (n, 1)),
                   stiffness=np.full(n, 600.0), target_offset=np.tile([0.0, 0.0, -0.015], (n, 1)))


def test_intents_reject_bad_input():
    with pytest.raises(MethodError):
        Intents(times=np.array([0.1]), positions=np.zeros((1, 3)), quats=np.tile(Q_DOWN, (1, 1)))
    bad = np.zeros((3, 3))
    bad[1, 0] = np.nan
    with pytest.raises(MethodError):
        Intents(times=np.array([0.1, 0.2, 0.3]), positions=bad, quats=np.tile(Q_DOWN, (3, 1)))
    with pytest.raises(MethodError):
        Intents(times=np.array([0.2, 0.1, 0.3]), positions=np.zeros((3, 3)), quats=np.tile(Q_DOWN, (3, 1)))


def test_interpolation_passes_through_waypoints():
    times = np.array([0.0, 0.1, 0.3])
    pos = np.array([[0, 0, 0], [0.01, 0, 0], [0.01, 0.02, 0]], float)
    seg = interpolate_waypoints(times, pos, np.tile(Q_DOWN, (3, 1)), 0.0, DT)
    for t, p in zip(times, pos):
        np.testing.assert_allclose(seg.state(t)[0], p, atol=1e-9)
    np.testing.assert_allclose(seg.state(0.05)[2], [0.1, 0, 0], atol=1e-9)  # 1 cm in 0.1 s


def test_dp_starts_at_running_reference_and_reaches_intents():
    m = make_method("dp")
    rs = _state()
    m.reset(None, rs, 0.0)
    it = _line_intents()
    seg = m.plan(it, rs, 0.05)
    # take-over at t = 0.05: the segment starts where the hold reference is
    np.testing.assert_allclose(seg.positions[0], rs.tool_pose[:3, 3], atol=1e-12)
    # and goes straight through each intent at its time
    for t, p in zip(it.times, it.positions):
        np.testing.assert_allclose(m.reference(t).pose[:3, 3], p, atol=1e-9)
    # before the take-over the old (hold) segment is still active
    np.testing.assert_allclose(m.reference(0.049).pose[:3, 3], rs.tool_pose[:3, 3])
    assert m.controller_overrides()["force"]["active"] is False


def test_mdp_is_smooth_where_dp_jumps():
    """Noisy intents: DP's reference velocity jumps at every waypoint, MDP's DMP stays smooth."""
    rs = _state((0.5, 0.0, 0.15))
    accs = {}
    for name in ("dp", "mdp"):
        m = make_method(name)
        m.reset(None, rs, 0.0)
        seg = m.plan(_line_intents(jitter=0.004, seed=1), rs, 0.05)
        v = seg.velocities
        accs[name] = float(np.max(np.linalg.norm(np.diff(v, axis=0), axis=1) / DT))
    assert accs["mdp"] < 0.2 * accs["dp"], accs


def test_mdp_segments_join_with_continuous_velocity():
    rs = _state((0.5, 0.0, 0.15))
    m = make_method("mdp")
    m.reset(None, rs, 0.0)
    m.plan(_line_intents(0.0), rs, 0.05)
    v_before = m.reference(0.65).twist[:3]
    p_before = m.reference(0.65).pose[:3, 3]
    seg2 = m.plan(_line_intents(0.6, start=(0.5, 0.06)), rs, 0.65)
    np.testing.assert_allclose(seg2.positions[0], p_before, atol=1e-9)
    assert np.linalg.norm(seg2.velocities[0] - v_before) < 0.01 * max(np.linalg.norm(v_before), 1e-3) + 1e-6


@pytest.fixture(scope="module")
def plane_prior():
    from scp_wbc.methods.demo_prior import DemoPrior
    from scp_wbc.surface import SurfaceModel

    rng = np.random.default_rng(0)
    xy = rng.uniform([-0.15, -0.2], [0.15, 0.2], (800, 2))
    pts = np.column_stack([0.5 + xy[:, 0], xy[:, 1], np.full(len(xy), 0.15)])
    return DemoPrior(SurfaceModel.fit(pts, np.tile(Q_DOWN, (len(pts), 1))), force_ref=9.0, n_points=len(pts))


def test_scp_maps_intents_onto_the_surface_and_regulates_force(plane_prior):
    m = make_method("scp", prior=plane_prior)
    rs = _state((0.5, 0.0, 0.152))
    m.reset(None, rs, 0.0)
    # intents 6 mm off the plane, tilted by 10 deg: mapped onto z = 0.15 with the tool on -n
    it = _line_intents(z=0.156)
    tilt = qt.quat_from_rotvec(np.array([np.radians(10), 0, 0]))
    it.quats = qt.mul(np.tile(tilt, (len(it), 1)), it.quats)
    seg = m.plan(it, rs, 0.05)
    np.testing.assert_allclose(seg.mapped_positions[:, 2], 0.15, atol=5e-4)
    late = seg.index(1.0)
    assert abs(seg.positions[late, 2] - 0.15) < 1e-3
    cmd = m.reference(1.0)
    assert cmd.contact_active and cmd.force_normal == pytest.approx(9.0)
    np.testing.assert_allclose(cmd.contact_normal, [0, 0, 1], atol=1e-3)
    # tool axis on the inward normal despite the intents' tilt
    assert np.degrees(np.arccos(-cmd.pose[2, 2])) < 0.5
    assert {"mapping", "dmp_fit"} <= set(seg.info["timing"])


def test_scp_keeps_approach_intents_in_free_space(plane_prior):
    m = make_method("scp", prior=plane_prior)
    rs = _state((0.5, 0.0, 0.2))
    m.reset(None, rs, 0.0)
    it = _line_intents(z=0.2, speed=0.0)  # 5 cm above the plane: an approach pose, not a wipe
    seg = m.plan(it, rs, 0.05)
    assert np.all(seg.positions[:, 2] > 0.19)
    assert not m.reference(1.0).contact_active
    assert m.reference(1.0).force_normal is None
    # the contact frame is S under the reference (the controller's approach limit measures the
    # tool's height from it), not the reference 5 cm above S
    cmd = m.reference(1.0)
    np.testing.assert_allclose(cmd.contact_point, [cmd.pose[0, 3], cmd.pose[1, 3], 0.15], atol=1e-3)
    # also beyond the demonstrated region (x up to 0.65 here), where S is extrapolated
    m.reset(None, _state((0.7, 0.0, 0.2)), 0.0)
    m.plan(_line_intents(z=0.2, start=(0.7, 0.0), speed=0.0), _state((0.7, 0.0, 0.2)), 0.05)
    cmd = m.reference(1.0)
    assert cmd.pose[0, 3] > 0.66 and cmd.pose[2, 3] > 0.19
    np.testing.assert_allclose(cmd.contact_point, [cmd.pose[0, 3], cmd.pose[1, 3], 0.15], atol=3e-3)


def test_scp_keeps_force_regulation_through_a_lift_off_until_the_reference_is_off(plane_prior):
    """Touching, intents rising 5 cm off S: force stays on until the reference has left S."""
    m = make_method("scp", prior=plane_prior)
    rs = _state((0.5, 0.0, 0.15))
    rs.force_normal = 9.0
    m.reset(None, rs, 0.0)
    it = _line_intents(z=0.2, speed=0.05)
    it.positions[:, 2] = np.linspace(0.16, 0.2, len(it))
    seg = m.plan(it, rs, 0.05)
    assert seg.contact[0] and not seg.contact[-1]
    release = int(np.flatnonzero(~seg.contact)[0])
    assert seg.positions[release, 2] - 0.15 >= m.config.free_distance[0] - 1e-3
    assert np.all(seg.contact[:release])


def test_scp_lifts_where_the_policy_predicts_no_force_and_wipes_where_it_predicts_contact(plane_prior):
    """Sponge band (intents within 3 cm of S go on S): 2.5 cm-high intents are a lift only when
    the predicted normal force says so; a single low-force sample inside a wipe does not lift."""
    from scp_wbc.methods.scp import SCPConfig

    rs = _state((0.5, 0.0, 0.17))
    z = {}
    for label, force, lift in (("lift", 0.2, 2.0), ("wipe", 9.0, 2.0), ("off", 0.2, None)):
        m = make_method("scp", prior=plane_prior, config=SCPConfig(free_distance=(0.03, 0.06), lift_force=lift))
        m.reset(None, rs, 0.0)
        it = _line_intents(z=0.175, speed=0.02)
        it.force = np.full(len(it), force)
        m.plan(it, rs, 0.05)
        z[label] = m.reference(1.2).pose[2, 3] - 0.15
        if label == "lift":
            assert not m.reference(1.2).contact_active
    assert z["lift"] > 0.02                      # kept at the predicted height
    assert abs(z["wipe"]) < 0.008 and abs(z["off"]) < 0.008  # on S (pressed at most the tool's depth)
    m = make_method("scp", prior=plane_prior, config=SCPConfig(lift_force=2.0))
    f = np.full(16, 9.0)
    f[5] = 0.0
    assert not m.lift_offs(f, 16).any()         # one outlier: the median of three keeps it a wipe
    f[5:8] = 0.0
    assert m.lift_offs(f, 16)[5:8].all() and m.lift_offs(f, 16).sum() == 3
    f[6] = np.nan                                # a NaN from the policy never counts as a lift
    assert not m.lift_offs(f, 16).any()
    assert not m.lift_offs(np.full(16, np.nan), 16).any()
    with pytest.raises(MethodError):
        m.lift_offs(np.zeros(5), 16)


def test_scp_brings_a_hovering_tool_back_onto_the_surface_after_lift_time(plane_prior):
    """Intents 4 cm above S are kept in free space for lift_time s after the last touch; then
    every intent goes on S until the tool touches again."""
    from scp_wbc.methods.scp import SCPConfig

    m = make_method("scp", prior=plane_prior, config=SCPConfig(lift_time=1.0))
    rs = _state((0.5, 0.0, 0.19))
    m.reset(None, rs, 0.0)

    def plan(t_obs: float, force: float) -> tuple[float, float, bool]:
        """(mapped intents' highest point, segment end height above S, grounded) in m."""
        rs.force_normal = force
        seg = m.plan(_line_intents(t_obs=t_obs, z=0.19, speed=0.02), rs, t_obs + 0.05)
        return (float(seg.mapped_positions[:, 2].max() - 0.15), float(seg.positions[-1, 2] - 0.15),
                bool(seg.info["grounded"]))

    top, end, g = plan(0.0, 0.0)
    assert top > 0.035 and end > 0.035 and not g  # within lift_time of the start: hovering allowed
    top, end, g = plan(1.2, 0.0)
    assert g and abs(top) < 1e-3 and end < 0.03    # 1.25 s without a touch: every intent on S, descending
    assert m.reference(1.2 + 1.6).contact_active
    top, end, g = plan(3.0, 9.0)
    assert top > 0.035 and not g                  # it touched: the lift is the policy's again
    off = make_method("scp", prior=plane_prior)    # lift_time unset: hovers as long as the policy does
    off.reset(None, _state((0.5, 0.0, 0.19)), 0.0)
    seg = off.plan(_line_intents(t_obs=30.0, z=0.19, speed=0.02), _state((0.5, 0.0, 0.19)), 30.05)
    assert seg.mapped_positions[:, 2].min() - 0.15 > 0.035


def test_scp_never_sends_the_reference_deep_below_the_surface(plane_prior):
    """Intents 3 cm below S outside the demonstrated region: reference held within max_depth."""
    m = make_method("scp", prior=plane_prior)
    rs = _state((0.5, 0.25, 0.152))
    rs.force_normal = 9.0
    m.reset(None, rs, 0.0)
    it = _line_intents(z=0.12, start=(0.5, 0.25), speed=0.02)
    seg = m.plan(it, rs, 0.05)
    assert np.all(seg.mapped_positions[:, 2] >= 0.15 - m.max_depth - 1e-6)
    assert np.all(seg.positions[:, 2] >= 0.15 - m.max_depth - 2e-3)
    assert np.all(seg.contact)


def test_scp_touches_down_no_faster_than_the_approach_speed(plane_prior):
    """Intents dropping from 5 cm onto S at once: the reference slows down near S (when asked)."""
    from scp_wbc.methods.scp import SCPConfig

    m = make_method("scp", prior=plane_prior, config=SCPConfig(approach_speed=0.1))
    rs = _state((0.5, 0.0, 0.2))
    m.reset(None, rs, 0.0)
    it = _line_intents(z=0.15, speed=0.05)
    seg = m.plan(it, rs, 0.05)
    z = seg.positions[:, 2] - 0.15
    band = z < m.config.approach_band - 1e-3
    fall = -np.diff(z) / seg.dt
    assert np.all(fall[band[1:]] <= 1.1 * m.config.approach_speed)  # limit applied on 20 ms samples
    assert z[-1] < m.config.free_distance[0] and seg.contact[-1]


def test_scp_reregisters_a_displaced_surface(plane_prior):
    """Touched points 4 mm above the model: the correction moves the mapped path up by 4 mm."""
    m = make_method("scp", prior=plane_prior)
    rs = _state((0.5, 0.0, 0.154))
    m.reset(None, rs, 0.0)
    rng = np.random.default_rng(3)
    touched = np.column_stack([0.5 + rng.uniform(-0.05, 0.05, 60), rng.uniform(-0.05, 0.05, 60), np.full(60, 0.154)])
    rs.contact_points = touched
    seg = m.plan(_line_intents(z=0.156), rs, 0.05)
    np.testing.assert_allclose(seg.mapped_positions[:, 2], 0.154, atol=5e-4)
    assert seg.info["correction"][0] == pytest.approx(0.004, abs=3e-4)


def test_scp_can_show_the_policy_the_tool_pose_as_on_the_demonstrated_surface(plane_prior):
    """A plane raised 5 mm and tilted 2 deg about x: once re-registered, a tool pose lying on it
    (on its normal) is observed where it would lie on the demonstrated plane, with the tool axis
    on that plane's normal; without ``observe_registered`` the policy sees the pose as measured."""
    from scp_wbc.methods.scp import SCPConfig

    tilt = np.tan(np.radians(2.0))
    rng = np.random.default_rng(4)
    xy = np.column_stack([rng.uniform(-0.08, 0.08, 80), rng.uniform(-0.08, 0.08, 80)])
    touched = np.column_stack([0.5 + xy[:, 0], xy[:, 1], 0.155 + tilt * xy[:, 1]])
    n_moved = np.array([0.0, -tilt, 1.0]) / np.hypot(tilt, 1.0)
    pose = np.eye(4)
    pose[:3, 3] = [0.52, 0.06, 0.155 + tilt * 0.06]
    R_tool = qt.quat_to_matrix(Q_DOWN)
    axis = np.cross(np.array([0.0, 0.0, 1.0]), n_moved)
    pose[:3, :3] = qt.quat_to_matrix(qt.quat_from_rotvec(axis / np.linalg.norm(axis) * np.arcsin(np.linalg.norm(axis)))) @ R_tool
    for observe in (True, False):
        m = make_method("scp", prior=plane_prior, config=SCPConfig(observe_registered=observe))
        rs = _state((0.5, 0.0, 0.155))
        m.reset(None, rs, 0.0)
        np.testing.assert_array_equal(m.observed_tool_pose(pose), pose)  # nothing fitted yet
        rs.contact_points = touched
        m.plan(_line_intents(z=0.157), rs, 0.05)
        a, b, c = m.correction.coef
        assert a == pytest.approx(0.005, abs=5e-4) and abs(c if abs(c) > abs(b) else b) > 0.5 * tilt
        seen = m.observed_tool_pose(pose)
        if not observe:
            np.testing.assert_array_equal(seen, pose)
            continue
        assert abs(seen[2, 3] - 0.15) < 1.5e-3  # back on the demonstrated plane, within the ridge's shrinkage
        np.testing.assert_allclose(seen[:2, 3], pose[:2, 3], atol=1e-3)
        # the tool axis, 2 deg off the demonstrated normal, is now off it by what the fitted tilt
        # leaves (the ridge shrinks the slope a little): the angle between the moved plane's
        # normal and the corrected model's
        fr = m.surface.frame
        n_fit = np.array([0.0, 0.0, 1.0]) - b * fr.axes[:, 0] - c * fr.axes[:, 1]
        left = np.degrees(np.arccos(np.clip(n_fit @ n_moved / np.linalg.norm(n_fit), -1, 1)))
        seen_tilt = np.degrees(np.arccos(np.clip(-seen[2, 2], -1, 1)))
        assert seen_tilt == pytest.approx(left, abs=0.05) and seen_tilt < 1.0
        np.testing.assert_allclose(seen[:3, :3] @ seen[:3, :3].T, np.eye(3), atol=1e-9)


def test_acp_uses_predicted_stiffness_and_virtual_target():
    m = make_method("acp")
    rs = _state((0.5, 0.0, 0.15))
    m.reset(None, rs, 0.0)
    it = _line_intents()
    m.plan(it, rs, 0.05)
    cmd = m.reference(1.0)
    assert cmd.mode == "impedance"
    assert cmd.stiffness[2] == pytest.approx(600.0)
    np.testing.assert_allclose(cmd.virtual_target[:3, 3] - cmd.pose[:3, 3], [0, 0, -0.015], atol=1e-9)
    with pytest.raises(MethodError):
        m.plan(Intents(times=it.times, positions=it.positions, quats=it.quats), rs, 0.7)


def test_acp_stiffness_is_along_the_tool_axes_and_the_loop_passes_them_on(monkeypatch):
    """ACP's command gives its stiffness in the frame of the reference pose; the closed loop hands
    the controller that stiffness with that frame (the impedance law rotates it as a whole), not a
    world diagonal of it."""
    from scp_wbc.control import WholeBodyController
    from scp_wbc.eval.runner import ClosedLoop, LoopConfig, to_run_log
    from scp_wbc.methods.replay_policy import ReplayPolicy
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.stains import StainField
    from scp_wbc.sim.task import load_task

    m = make_method("acp")
    rs = _state()
    m.reset(None, rs, 0.0)
    m.plan(_line_intents(), rs, 0.05)
    cmd = m.reference(1.0)
    np.testing.assert_allclose(cmd.stiffness_frame, cmd.pose[:3, :3])

    seen = []
    update = WholeBodyController.update

    def spy(self, q, dq, tau, ref, contact=None):
        if ref.stiffness is not None:
            seen.append((ref.stiffness.copy(), ref.stiffness_frame.copy(), ref.pose[:3, :3].copy()))
        return update(self, q, dq, tau, ref, contact)

    monkeypatch.setattr(WholeBodyController, "update", spy)
    task, robot = load_task("windscreen"), load_robot("iiwa14")
    expert = ClosedLoop(task, robot, make_method("expert"), loop=LoopConfig(time_budget=0.3)).run(
        StainField.from_spec(task.stains, task.surface.size, np.random.default_rng(0)), seed=0)
    policy = ReplayPolicy(to_run_log(expert))
    ClosedLoop(task, robot, make_method("acp"), policy, loop=LoopConfig(time_budget=0.6, latency=0.05)).run(
        StainField.from_spec(task.stains, task.surface.size, np.random.default_rng(0)), seed=0)
    assert len(seen) > 100
    K, frame, R = seen[-1]
    np.testing.assert_allclose(frame, R, atol=1e-12)  # the virtual target's rotation is the pose's
    assert K[0] == K[1] == 1500.0 and K[2] < K[0]  # tool-frame values, tangential stiff, normal soft
    assert abs(frame[2, 2]) < 0.95  # the windscreen tilts the tool: a world diagonal would differ


def test_unknown_method_is_a_clear_error():
    from scp_wbc.methods import UnknownMethodError

    with pytest.raises(UnknownMethodError, match="known: scp"):
        make_method("nope")


def test_primitive_through_jittery_intents_moves_no_faster_than_max_speed():
    """Intents that hover (2 mm of jitter: a path of many near-reversals) away from the running
    reference, which is still moving: the segment goes over to them at path speed, without the
    fast swings a cusp of the learned path would cause. The bend limit (``max_accel``, off by
    default; 3 m/s^2 here) slows the many small turns: a segment ends up to 12 mm short of the
    last intent (10 mm without it) and accelerates at about half the unlimited figure (median of
    the segments' peaks, 4.3 vs 8.3 m/s^2 here)."""
    from scp_wbc.methods.primitive import PrimitiveConfig, dmp_segment

    times = 0.1 * np.arange(1, 17)
    acc = {}
    limited = 3.0
    for limit, end_tol in ((limited, 0.012), (None, 0.01)):
        rng = np.random.default_rng(0)
        cfg = PrimitiveConfig(max_accel=limit)
        peak, acc[limit] = [], []
        for _ in range(60):
            centre = np.array([0.6, 0.0, 0.15]) + rng.normal(scale=0.02, size=3) * [1, 1, 0]
            pos = centre + rng.normal(scale=2e-3, size=(16, 3))
            p0 = centre + rng.normal(scale=0.02, size=3) * [1, 1, 0.3]
            v0 = rng.normal(scale=0.08, size=3)
            seg = dmp_segment(times, pos, np.tile(Q_DOWN, (16, 1)), 0.0, (p0, Q_DOWN, v0, np.zeros(3)), DT, cfg)
            assert np.allclose(seg.positions[0], p0, atol=1e-6)
            assert np.allclose(seg.velocities[0], v0, atol=1e-6)  # no jump at the take-over
            assert np.linalg.norm(seg.positions[-1] - pos[-1]) < end_tol
            k = min(len(seg), 800)  # the executed part (T_a = 8 intents)
            peak.append(np.linalg.norm(seg.velocities[:k], axis=1).max())
            acc[limit].append(np.linalg.norm(seg.accels[:k], axis=1).max())
        assert max(peak) < 1.1 * cfg.max_speed, max(peak)
    assert np.median(acc[limited]) < 0.6 * np.median(acc[None]), (np.median(acc[limited]), np.median(acc[None]))


def test_scp_keeps_wiping_intents_inside_the_demonstrated_region(plane_prior):
    """Intents sliding on the plane past the edge of the demonstrated region (y > 0.2 m): SCP
    holds them on the surface within ``contain_margin`` of the demonstrated points; without
    containment they would leave the board."""
    from scp_wbc.methods.scp import SCPConfig

    rs = _state((0.5, 0.1, 0.152))
    it = _line_intents(z=0.152, start=(0.5, 0.1), speed=0.2)  # y from 0.12 to 0.42 m
    m = make_method("scp", prior=plane_prior)
    m.reset(None, rs, 0.0)
    seg = m.plan(it, rs, 0.05)
    edge = 0.2 + plane_prior.surface.config.domain_radius  # the demonstrated region's border
    y = seg.mapped_positions[:, 1]
    assert y.max() < edge
    assert np.all(y[it.positions[:, 1] > edge] < 0.2 + m.config.contain_margin + 2e-3)  # pulled in
    np.testing.assert_allclose(seg.mapped_positions[:, 2], 0.15, atol=1e-3)
    assert seg.positions[:, 1].max() < edge
    assert m.reference(1.5).contact_active  # still wiping at the edge, force regulated
    free = make_method("scp", prior=plane_prior, config=SCPConfig(contain=False))
    free.reset(None, rs, 0.0)
    assert free.plan(it, rs, 0.05).mapped_positions[:, 1].max() > 0.4


def test_primitive_turning_over_a_short_path_turns_no_faster_than_max_angular_speed():
    """Intents that creep 5 mm while turning 0.5 rad about the normal, mostly in their first
    millimetre: on the arc-length phase that is a spin at several rad/s, which the wrist cannot
    follow. The segment slows its path speed there and turns at most ``max_angular_speed``;
    without the limit it turns > 4 rad/s."""
    from scp_wbc import quaternion as qt
    from scp_wbc.methods.primitive import PrimitiveConfig, dmp_segment

    times = 0.1 * np.arange(1, 17)
    x = np.concatenate([[0.0, 1e-3], np.linspace(1.3e-3, 5e-3, 14)])
    pos = np.array([0.6, 0.0, 0.15]) + np.outer(x, [1.0, 0.0, 0.0])
    yaw = np.concatenate([[0.0, 0.45], np.linspace(0.46, 0.5, 14)])
    quats = np.array([qt.mul(qt.quat_from_rotvec(np.array([0.0, 0.0, a])), Q_DOWN) for a in yaw])
    start = (np.array([0.6, 0.0, 0.15]), Q_DOWN, np.array([0.03, 0.0, 0.0]), np.zeros(3))
    peaks = {}
    for cap in (None, 1.5):
        seg = dmp_segment(times, pos, quats, 0.0, start, DT, PrimitiveConfig(max_angular_speed=cap))
        assert np.all(np.isfinite(seg.omegas))
        peaks[cap] = float(np.linalg.norm(seg.omegas, axis=1).max())
        if cap is not None:
            # still turning towards the intents, and still on the path
            assert qt.distance(seg.quats[0], seg.quats[-1]) > 0.3
            assert np.linalg.norm(seg.positions - pos[0], axis=1).max() < 0.01
    assert peaks[None] > 4.0, peaks
    assert peaks[1.5] < 1.5 * 1.1, peaks


def test_primitive_hold_turns_no_faster_than_max_angular_speed():
    """A hold (the intents stay put) that turns 1 rad within the first 0.1 s: its waypoint times
    are stretched so the slerp turns at ``max_angular_speed``."""
    from scp_wbc import quaternion as qt
    from scp_wbc.methods.primitive import PrimitiveConfig, dmp_segment

    times = 0.1 * np.arange(1, 17)
    p = np.array([0.6, 0.0, 0.15])
    turned = qt.mul(qt.quat_from_rotvec(np.array([0.0, 0.0, 1.0])), Q_DOWN)
    quats = np.tile(turned, (16, 1))
    seg = dmp_segment(times, np.tile(p, (16, 1)), quats, 0.0, (p, Q_DOWN, np.zeros(3), np.zeros(3)), DT,
                      PrimitiveConfig(max_angular_speed=1.5))
    assert seg.info.get("hold")
    w = np.linalg.norm(seg.omegas, axis=1)
    assert w.max() < 1.5 + 1e-6
    assert qt.distance(seg.quats[-1], turned) < 1e-6  # it still gets there (in 0.67 s, not 0.1 s)
