"""AL-DMP, Geo-DMP and the synchronised pose DMP."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from scp_wbc import quaternion as Q
from scp_wbc.dmp import (ArcLengthDMP, DMPConfig, DMPError, GeodesicQuaternionDMP, PathSpeedProfile, PoseDMP,
                         PoseState, geodesic_length, splice)

from .conftest import make_truth, tool_quats


def stroke(n: int, x0: float = -0.15, length: float = 0.25, amp: float = 0.03):
    """A wiping stroke over the bumps surface: positions (n, 3), contact orientations (n, 4)."""
    surf = make_truth("bumps")
    t = np.linspace(0.0, 1.0, n)
    x = x0 + length * t
    y = amp * np.sin(2 * np.pi * t)
    return surf.point(x, y), Q.make_continuous(tool_quats(surf, x, y))


def full_profile(dmp: PoseDMP, speed: float = 0.2, factor: float = 1.0) -> PathSpeedProfile:
    return PathSpeedProfile.constant(speed * factor, dmp.length / (speed * factor))


@pytest.mark.parametrize("n_points", [16, 120])
def test_reproduces_demonstrated_stroke(n_points):
    p, q = stroke(n_points)
    dmp = PoseDMP().fit(p, q)
    tr = dmp.plan(full_profile(dmp))
    dense_p, dense_q = stroke(4000)
    targets_p, targets_q = (p, q) if n_points == 16 else (dense_p, dense_q)
    dist, idx = cKDTree(tr.position).query(targets_p)
    ang = np.degrees(Q.distance(tr.quat[idx], targets_q))
    print(f"{n_points} pts: max pos err {dist.max() * 1e3:.3f} mm, max ori err {ang.max():.3f} deg")
    assert dist.max() < 1e-3
    assert ang.max() < 0.5
    assert np.linalg.norm(tr.position[-1] - p[-1]) < 1e-3


def test_spatial_path_independent_of_speed():
    p, q = stroke(16)
    dmp = PoseDMP().fit(p, q)
    ref = dmp.plan(full_profile(dmp))
    tree = cKDTree(ref.position)
    for factor in (0.5, 2.0):
        tr = dmp.plan(full_profile(dmp, factor=factor))
        assert abs(len(tr) - 1) > 0
        dist, idx = tree.query(tr.position)
        assert dist.max() < 5e-4
        assert np.degrees(Q.distance(tr.quat, ref.quat[idx])).max() < 0.5
        # path speed scales with the profile, direction of motion does not change
        assert np.isclose(np.median(np.linalg.norm(tr.velocity, axis=1)), 0.2 * factor, rtol=0.02)
    slow = dmp.plan(full_profile(dmp, factor=0.5))
    fast = dmp.plan(full_profile(dmp, factor=2.0))
    assert len(slow) == pytest.approx(4 * len(fast), rel=0.01)


def test_converges_to_goal_from_a_perturbed_start():
    p, q = stroke(16)
    cfg = DMPConfig(max_phase=3.0)
    dmp = PoseDMP(cfg).fit(p, q)
    start = PoseState(p[0] + [0.01, -0.005, 0.004], Q.mul(Q.quat_from_rotvec([0.1, -0.05, 0.08]), q[0]),
                      np.array([0.05, 0.1, 0.0]), np.array([0.3, 0.0, -0.2]))
    prof = PathSpeedProfile.constant(0.2, 3.0 * dmp.length / 0.2, start_speed=start.speed)
    tr = dmp.plan(prof, start)
    assert not tr.saturated
    assert np.linalg.norm(tr.position[-1] - p[-1]) < 1e-3
    assert np.degrees(Q.distance(tr.quat[-1], q[-1])) < 0.5
    # velocity in phase units decays: the path speed command alone keeps |v| finite, direction settles
    assert np.all(np.isfinite(tr.acceleration))


def test_segment_junction_has_no_velocity_jump():
    # intents at 10 Hz of a 0.15 m/s stroke (1.5 cm apart); segments of 16, executed for 8 steps
    speed = 0.15
    p, q = stroke(32, length=31 * 0.015, amp=0.01)
    first = PoseDMP().fit(p[:16], q[:16])
    old = first.plan(PathSpeedProfile.constant(speed, 1.2))
    t_sw = 0.8
    state = old.state_at(t_sw)
    rng = np.random.default_rng(0)
    nxt_p = p[8:24] + rng.normal(scale=1e-3, size=(16, 3))  # next intents, not on the old path
    second = PoseDMP().fit(nxt_p, q[8:24])
    new = second.plan(PathSpeedProfile.constant(speed, 0.8, start_speed=state.speed), state)
    jump_v = np.linalg.norm(new.velocity[0] - state.velocity)
    jump_w = np.linalg.norm(new.angular_velocity[0] - state.angular_velocity)
    print(f"junction: |dv| = {jump_v * 1e3:.4f} mm/s at {state.speed * 1e3:.1f} mm/s, |dw| = {jump_w:.2e} rad/s")
    assert jump_v < 0.01 * speed
    assert jump_w < 0.01 * max(np.linalg.norm(state.angular_velocity), 1e-3)
    assert np.linalg.norm(new.position[0] - state.position) < 1e-9
    assert Q.distance(new.quat[0], state.quat) < 1e-9
    # first samples after the switch move smoothly (no position step beyond speed * dt)
    joined = splice(old, new, t_sw, blend=0.1)
    steps = np.linalg.norm(np.diff(joined.position, axis=0), axis=1)
    assert steps.max() < 1.5 * speed * 1e-3
    dv = np.linalg.norm(np.diff(joined.velocity, axis=0), axis=1)
    assert dv.max() < 0.01 * speed
    dacc = np.linalg.norm(np.diff(joined.acceleration, axis=0), axis=1)
    k = joined.index_at(t_sw)
    assert dacc[k - 1:k + 2].max() < 5 * np.median(dacc) + 1e-3


@pytest.mark.parametrize("seed", range(5))
def test_accelerations_bounded_for_random_intents(seed):
    rng = np.random.default_rng(seed)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    base = np.linspace(0, 0.16, 16)[:, None] * direction
    p = base + rng.normal(scale=2e-3, size=(16, 3))
    q = Q.normalize(np.array([1.0, 0, 0, 0]) + rng.normal(scale=0.005, size=(16, 4)))  # ~0.6 deg jitter
    dmp = PoseDMP().fit(p, q)
    start = PoseState(p[0] + rng.normal(scale=2e-3, size=3), q[0], 0.1 * direction + rng.normal(scale=0.02, size=3),
                      rng.normal(scale=0.1, size=3))
    tr = dmp.plan(PathSpeedProfile.constant(0.1, 0.8, start_speed=start.speed), start)
    acc = np.linalg.norm(tr.acceleration, axis=1)
    alpha = np.linalg.norm(tr.angular_acceleration, axis=1)
    assert np.all(np.isfinite(tr.accel))
    assert acc.max() < 5.0, acc.max()
    assert alpha.max() < 20.0, alpha.max()
    # the twist is the derivative of the pose (within the interpolation error)
    dt = tr.t[1] - tr.t[0]
    fd = np.diff(tr.position, axis=0) / dt
    mid = 0.5 * (tr.velocity[1:] + tr.velocity[:-1])
    assert np.abs(fd - mid).max() < 0.02 * 0.1 + 2e-3


def test_arc_length_dmp_standalone_circle():
    r = 0.1
    th = np.linspace(0, np.pi / 2, 20)
    pts = np.stack([r * np.cos(th), r * np.sin(th), np.zeros_like(th)], axis=1)
    dmp = ArcLengthDMP().fit(pts)
    assert dmp.length == pytest.approx(r * np.pi / 2, rel=1e-4)
    pos, vel, acc = dmp.rollout(PathSpeedProfile.constant(0.1, dmp.length / 0.1))
    assert np.abs(np.linalg.norm(pos[:, :2], axis=1) - r).max() < 2e-4
    speed = np.linalg.norm(vel, axis=1)
    assert np.abs(speed[5:-5] - 0.1).max() < 0.01
    # centripetal acceleration v^2 / r
    assert np.median(np.linalg.norm(acc, axis=1)) == pytest.approx(0.1**2 / r, rel=0.05)


def test_geodesic_dmp_standalone():
    axis = np.array([0.3, 0.4, -0.5]) / np.linalg.norm([0.3, 0.4, -0.5])
    ang = np.linspace(0.0, 1.2, 30) + 0.05 * np.sin(np.linspace(0, 3, 30))
    q = Q.mul(Q.quat_from_rotvec(ang[:, None] * axis), Q.normalize(np.array([0.9, 0.1, -0.3, 0.2])))
    g = geodesic_length(q)
    assert g[-1] == pytest.approx(np.sum(np.abs(np.diff(ang))), rel=1e-9)
    dmp = GeodesicQuaternionDMP().fit(q)
    assert dmp.length == pytest.approx(g[-1])
    prof = PathSpeedProfile.constant(0.5, dmp.length / 0.5)  # rad/s
    quats, omega, alpha = dmp.rollout(prof)
    idx = cKDTree(Q.canonical(quats)).query(Q.canonical(q))[1]
    assert np.degrees(Q.distance(quats[idx], q)).max() < 0.5
    # rotation stays about the demo axis
    w_dir = omega[10:-10] / np.linalg.norm(omega[10:-10], axis=1, keepdims=True)
    assert np.min(np.abs(w_dir @ axis)) > 0.99
    assert np.median(np.linalg.norm(omega, axis=1)) == pytest.approx(0.5, rel=0.05)


def test_bad_inputs():
    p, q = stroke(16)
    with pytest.raises(DMPError, match="at least two"):
        PoseDMP().fit(p[:1], q[:1])
    bad = p.copy()
    bad[4, 2] = np.nan
    with pytest.raises(DMPError, match="NaN"):
        PoseDMP().fit(bad, q)
    with pytest.raises(DMPError, match="coincide"):
        PoseDMP().fit(np.tile(p[:1], (5, 1)), q[:5])
    with pytest.raises(DMPError, match="quats"):
        PoseDMP().fit(p, q[:10])
    with pytest.raises(DMPError, match="quats"):
        PoseDMP().fit(p, np.zeros_like(q))
    with pytest.raises(DMPError, match="fit"):
        PoseDMP().plan(PathSpeedProfile.constant(0.1, 0.5))
    with pytest.raises(DMPError, match="does not change"):
        GeodesicQuaternionDMP().fit(np.tile([1.0, 0, 0, 0], (5, 1)))
    with pytest.raises(DMPError):
        PathSpeedProfile.constant(-0.1, 1.0)
    # non-unit quaternions are normalised
    a = PoseDMP().fit(p, q).plan(PathSpeedProfile.constant(0.2, 0.5))
    b = PoseDMP().fit(p, 3.0 * q).plan(PathSpeedProfile.constant(0.2, 0.5))
    assert np.allclose(a.quat, b.quat)


def test_next_segment_chains_a_stroke():
    from scp_wbc.dmp import next_segment

    speed = 0.15
    p, q = stroke(48, length=47 * 0.015, amp=0.01)
    ref = next_segment(None, 0.0, p[:16], q[:16], 1.2, speed=speed)
    for k, t_sw in ((8, 0.8), (16, 1.6), (24, 2.4)):
        ref = next_segment(ref, t_sw, p[k:k + 16], q[k:k + 16], 1.2, speed=speed, blend=0.05)
    dt = np.diff(ref.t)
    assert np.allclose(dt, 1e-3)
    dv = np.linalg.norm(np.diff(ref.velocity, axis=0), axis=1)
    for t_sw in (0.8, 1.6, 2.4):  # no velocity jump across any junction
        k = ref.index_at(t_sw)
        assert dv[k - 2:k + 2].max() < 0.01 * speed
    # the reference stays on the demonstrated stroke
    dist, _ = cKDTree(stroke(4000, length=47 * 0.015, amp=0.01)[0]).query(ref.position)
    assert dist.max() < 1e-3


@pytest.mark.parametrize("noise", [0.0, 5e-4])
def test_a_reversal_is_learned_as_a_bounded_turn(noise):
    """Back-and-forth wiping: a stroke that turns back on itself (a cusp of the path)."""
    rng = np.random.default_rng(1)
    out = np.linspace(0.0, 0.05, 8)
    s = np.concatenate([out, out[::-1][1:]])
    p = np.stack([0.5 + s, np.zeros_like(s), np.full_like(s, 0.15)], axis=1) + rng.normal(scale=noise, size=(len(s), 3))
    q = np.tile([0.0, 1.0, 0.0, 0.0], (len(s), 1))
    dmp = PoseDMP().fit(p, q)
    tr = dmp.plan(PathSpeedProfile.constant(0.1, dmp.length / 0.1))
    speed = np.linalg.norm(tr.velocity, axis=1)
    acc = np.linalg.norm(tr.acceleration, axis=1)
    assert np.all(np.isfinite(tr.accel))
    # |v| = ds/dt on the learned path, within the rounding of the turn
    assert speed.max() < 0.15, speed.max()
    # a turn of radius >= min_radius at 0.1 m/s needs ~1 m/s^2; unbounded curvature would not
    assert acc.max() < 0.1**2 / DMPConfig().min_radius * 5, acc.max()
    # it goes out to the far end and comes back
    assert tr.position[:, 0].max() > 0.5 + 0.04
    assert abs(tr.position[-1, 0] - p[-1, 0]) < 5e-3


def test_start_angular_velocity_is_not_amplified_when_the_path_speeds_up():
    """A segment starting at 5 mm/s while the tool turns at 1 rad/s, then speeding up to 0.1 m/s:
    the reference must not turn 20 times faster once the phase rate has risen."""
    p, q = stroke(16, length=0.1)
    dmp = PoseDMP().fit(p, q)
    d = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    start = PoseState(p[0], q[0], 0.005 * d, np.array([0.0, 0.0, 1.0]))
    tr = dmp.plan(PathSpeedProfile.constant(0.1, dmp.length / 0.1, start_speed=0.005, blend_time=0.2), start)
    omega = np.linalg.norm(tr.angular_velocity, axis=1)
    assert np.all(np.isfinite(omega))
    assert omega.max() < 1.5, omega.max()


def test_a_limited_profile_keeps_under_the_limit_and_decelerates_within_max_accel():
    """0.2 m/s cruise over a path whose speed limit drops to 0.02 m/s between 0.05 and 0.06 m:
    the limited profile is under the limit everywhere, slows down ahead of the drop at no more
    than max_accel, keeps the original speed where the limit is far, and s stays consistent."""
    from scp_wbc.dmp import PathSpeedProfile

    prof = PathSpeedProfile.constant(0.2, 1.0, 1000.0, start_speed=0.2)
    h = 0.001
    grid = np.arange(0.0, 0.3, h)
    v_cap = np.where((grid >= 0.05) & (grid <= 0.06), 0.02, 10.0)
    lim = prof.limited(v_cap, h, max_accel=2.0)
    cap_at = np.interp(lim.s, grid, v_cap)
    assert np.all(lim.ds <= np.maximum(cap_at, np.sqrt(0.02**2 + 2 * 2.0 * np.abs(lim.s - 0.05))) + 1e-9)
    inside = (lim.s >= 0.05) & (lim.s <= 0.06)
    assert inside.any() and np.all(lim.ds[inside] <= 0.02 + 1e-9)
    assert np.min(np.gradient(lim.ds, lim.t)) > -2.0 * 1.05  # deceleration within max_accel
    np.testing.assert_allclose(lim.ds[:50], 0.2)  # far from the drop: unchanged
    np.testing.assert_allclose(np.diff(lim.s), lim.ds[:-1] * np.diff(lim.t), atol=1e-12)
    assert lim.s[-1] < prof.s[-1]  # slower, so less path in the same time
