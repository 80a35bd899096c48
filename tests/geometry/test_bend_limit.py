"""The bend limit of PoseDMP.plan (``max_accel``): sharp turns and reversals at bounded acceleration."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import savgol_filter

from scp_wbc.dmp import DMPError, PathSpeedProfile, PoseDMP, PoseState

Q_DOWN = np.array([0.0, 1.0, 0.0, 0.0])
DT = 1e-3


def _filtered_peak(tr) -> float:
    """Peak |acceleration| (m/s^2) over 0.1 s Savitzky-Golay windows, as the evaluation measures the
    tool, with 0.2 s of the running motion (the start velocity, held) before the segment."""
    lead = tr.position[0] + np.outer(np.arange(-200, 0) * DT, tr.velocity[0])
    p = np.concatenate([lead, tr.position])
    return float(np.linalg.norm(savgol_filter(p, 101, 3, deriv=2, delta=DT, axis=0), axis=1)[150:-50].max())


def _reversal(max_accel: float | None, v0: float = 0.17):
    """A segment whose waypoints run back along -x (0.15 m/s) while the reference still moves at
    ``v0`` along +x: a stroke reversal at a hand-over."""
    p0 = np.array([0.6, 0.0, 0.15])
    s = np.linspace(0.0, 0.15, 16)
    p = p0 - np.stack([s, np.zeros_like(s), np.zeros_like(s)], axis=1)
    dmp = PoseDMP().fit(p, np.tile(Q_DOWN, (16, 1)))
    start = PoseState(p0, Q_DOWN, np.array([v0, 0.0, 0.0]), np.zeros(3))
    prof = PathSpeedProfile.constant(0.15, 1.0, 1.0 / DT, start_speed=v0, blend_time=0.15)
    return dmp, start, prof, dmp.plan(prof, start, max_accel=max_accel)


def test_a_reversal_at_the_start_turns_within_the_limit_and_keeps_the_start_velocity():
    _, _, _, free = _reversal(None)
    _, _, _, lim = _reversal(1.5)
    # without the limit the learned path turns within millimetres: several m/s^2
    assert _filtered_peak(free) > 4.0, _filtered_peak(free)
    # bend term <= 1.5 plus the tangential braking (max_path_accel, 1 m/s^2): about 2 m/s^2
    assert _filtered_peak(lim) < 2.5, _filtered_peak(lim)
    # the world speed stays near the profile's (0.17 m/s) while the start velocity decays
    assert np.linalg.norm(lim.velocity, axis=1).max() < 0.17 * 1.06
    for tr in (free, lim):  # continuous at the hand-over: the running velocity, the running pose
        np.testing.assert_allclose(tr.velocity[0], [0.17, 0.0, 0.0], atol=1e-6)
        np.testing.assert_allclose(tr.position[0], [0.6, 0.0, 0.15], atol=1e-9)
        assert np.abs(np.diff(tr.velocity, axis=0)).max() < 0.01  # no jump between samples (1 ms)
    # the limited path carries on further along +x before it turns (a wider turn), then comes back
    assert lim.position[:, 0].max() > free.position[:, 0].max() + 2e-3
    assert lim.position[-1, 0] < 0.6 - 0.05


def test_the_start_rate_is_lowered_only_when_the_start_cannot_be_slowed_in_time():
    dmp, start, prof, _ = _reversal(1.5)
    L = dmp.length
    r = dmp.start_rate(0.17, start.position, start.velocity, float(prof.s[-1]) / L, 1.5, 1.0)
    assert 1e-3 <= r < 0.17 * 0.8, r
    # a start along the path: nothing to turn, the start speed stands
    along = PoseState(start.position, Q_DOWN, np.array([-0.15, 0.0, 0.0]), np.zeros(3))
    assert dmp.start_rate(0.15, along.position, along.velocity, float(prof.s[-1]) / L, 1.5, 1.0) == 0.15
    # at rest there is nothing to carry on along (a caller's profile may still start moving)
    assert dmp.start_rate(0.1, start.position, np.zeros(3), float(prof.s[-1]) / L, 1.5, 1.0) == 0.1


def test_a_straight_path_is_not_slowed_and_matches_the_unlimited_plan():
    p = np.stack([np.linspace(0.5, 0.7, 12), np.zeros(12), np.full(12, 0.15)], axis=1)
    dmp = PoseDMP().fit(p, np.tile(Q_DOWN, (12, 1)))
    start = PoseState(p[0], Q_DOWN, np.array([0.1, 0.0, 0.0]), np.zeros(3))
    prof = PathSpeedProfile.constant(0.1, 1.5, 1.0 / DT, start_speed=0.1)
    a, b = dmp.plan(prof, start), dmp.plan(prof, start, max_accel=1.5)
    np.testing.assert_allclose(b.position, a.position, atol=1e-9)
    np.testing.assert_allclose(b.velocity, a.velocity, atol=1e-9)


@pytest.mark.parametrize("limit", [1.0, 2.0])
def test_a_sharp_corner_is_taken_slower(limit):
    """An L-shaped path (a 90 degree corner rounded to the DMP's minimum radius) entered at 0.3 m/s:
    with the limit the acceleration stays near it; unlimited it is far above it."""
    leg = np.linspace(0.0, 0.08, 9)
    p = np.concatenate([np.stack([0.5 + leg, np.zeros(9)], 1), np.stack([np.full(8, 0.58), leg[1:]], 1)])
    p = np.concatenate([p, np.full((len(p), 1), 0.15)], axis=1)
    dmp = PoseDMP().fit(p, np.tile(Q_DOWN, (len(p), 1)))
    start = PoseState(p[0], Q_DOWN, np.array([0.3, 0.0, 0.0]), np.zeros(3))
    prof = PathSpeedProfile.constant(0.3, dmp.length / 0.3 + 0.5, 1.0 / DT, start_speed=0.3)
    free = dmp.plan(prof, start)
    lim = dmp.plan(prof, start, max_accel=limit)
    peak_free, peak_lim = _filtered_peak(free), _filtered_peak(lim)
    assert peak_free > 3 * limit, peak_free
    # bend term under the limit; the tangential slow-down (max_path_accel, 1 m/s^2) comes on top
    assert peak_lim < limit + 1.0, peak_lim
    np.testing.assert_allclose(lim.velocity[0], [0.3, 0.0, 0.0], atol=1e-6)  # no jump at the start
    assert np.linalg.norm(lim.velocity, axis=1).min() < 0.3 * 0.5  # it slowed for the corner
    assert lim.position[:, 1].max() > 0.03  # and went round it


def test_a_non_positive_limit_is_refused():
    dmp, start, prof, _ = _reversal(None)
    for bad in (0.0, -1.0):
        with pytest.raises(DMPError, match="max_accel"):
            dmp.plan(prof, start, max_accel=bad)
