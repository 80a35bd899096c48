"""Metrics on hand-made run logs give hand-computed values."""

from dataclasses import replace

import numpy as np
import pytest

from scp_wbc.eval.log import RunLog, RunLogError
from scp_wbc.eval.metrics import (aggregate, awt, contact_loss_fraction, curvature_profile, failure_mode,
                                  last_removal_time, lifted_with_cells_left, peak_force, sae, success,
                                  touchdown_speeds, trial_metrics, acceleration_profile)


def make_log(T=121, dt=1 / 120, **over):
    t = np.arange(T) * dt
    n = 3
    base = dict(time=t, q=np.zeros((T, n)), dq=np.zeros((T, n)), tau=np.zeros((T, n)),
                tool_pos=np.zeros((T, 3)), tool_quat=np.tile([1.0, 0, 0, 0], (T, 1)), force_est=np.zeros(T),
                force_gt=np.zeros(T), in_contact=np.zeros(T, bool), contact_cmd=np.zeros(T, bool),
                stroke_id=-np.ones(T, np.int32), stains_remaining=np.zeros(T, np.int32),
                surface_distance=np.zeros(T), ori_error=np.zeros(T), cell_wipes=np.array([1, 2, 2, 3]),
                events=[], meta={"time_budget": 10.0})
    base.update(over)
    return RunLog(**base)


def test_success_requires_clean_in_budget_and_no_unsafe_event():
    T = 121
    rem = np.r_[np.full(60, 5), np.zeros(T - 60)].astype(int)
    assert success(make_log(stains_remaining=rem))
    assert not success(make_log(stains_remaining=np.full(T, 1)))
    assert not success(make_log(stains_remaining=rem, meta={"time_budget": 0.3}))  # clean at 0.5 s
    assert not success(make_log(stains_remaining=rem, events=[{"kind": "over_force", "time": 0.2, "detail": ""}]))


def test_awt_is_mean_wipes_over_successful_trials():
    ok = make_log(cell_wipes=np.array([1, 1, 2, 2]))          # 1.5
    ok2 = make_log(cell_wipes=np.array([1, 2, 3]))            # 2.0
    bad = make_log(cell_wipes=np.array([9, 9]), stains_remaining=np.ones(121, int))
    assert awt([ok, ok2, bad]) == pytest.approx(1.75)
    assert awt([bad]) is None


def test_sae_during_contact_only():
    T = 121
    d = np.zeros(T)
    o = np.zeros(T)
    c = np.zeros(T, bool)
    c[10:20] = True
    d[10:15], d[15:20] = 0.002, -0.004      # |d| mean 3 mm, max 4 mm
    o[10:20] = np.deg2rad(2.0)
    d[50] = 1.0                              # not in contact: ignored
    p, q = sae(make_log(surface_distance=d, ori_error=o, in_contact=c))
    assert p.mean == pytest.approx(3.0) and p.max == pytest.approx(4.0) and p.n == 10
    assert q.mean == pytest.approx(2.0)


def test_acceleration_and_curvature_of_a_circle():
    # circle of radius 0.1 m at 0.1 m/s: |a| = v^2/r = 0.1 m/s^2, curvature 10 1/m
    T = 1200
    t = np.arange(T) / 120
    w = 1.0
    pos = np.stack([0.1 * np.cos(w * t), 0.1 * np.sin(w * t), np.zeros(T)], axis=1)
    log = make_log(T=T, tool_pos=pos)
    _, acc = acceleration_profile(log)
    _, k = curvature_profile(log)
    assert np.median(acc) == pytest.approx(0.1, rel=0.02)
    assert np.median(k) == pytest.approx(10.0, rel=0.02)
    # a straight line at constant speed: no acceleration, no curvature
    line = make_log(T=T, tool_pos=np.stack([0.05 * t, np.zeros(T), np.zeros(T)], axis=1))
    assert acceleration_profile(line)[1].max() < 1e-9
    assert curvature_profile(line)[1].max() < 1e-6


def test_contact_loss_fraction_and_peak_force():
    T = 121
    t = np.arange(T) / 120
    cmd = (t >= 0.2)                      # contact requested from 0.2 s
    c = cmd.copy()
    c[(t >= 0.2) & (t < 0.45)] = False    # touch-down transient (inside the 0.3 s settle window)
    c[(t >= 0.6) & (t < 0.7)] = False     # a real loss of 0.1 s
    log = make_log(contact_cmd=cmd, in_contact=c, force_gt=np.linspace(0, 12, T))
    m = cmd & (t >= 0.5)
    expected = np.mean(~c[m])
    assert contact_loss_fraction(log) == pytest.approx(expected)
    assert expected == pytest.approx(12 / np.sum(m), abs=1e-12)
    assert peak_force(log) == pytest.approx(12.0)


def test_touchdown_speeds_one_per_contact_onset():
    """Two landings, at 0.06 and 0.12 m/s, with a lift in between."""
    T = 240
    t = np.arange(T) / 120
    d = np.select([t < 0.5, t < 1.0, t < 1.25], [0.03 - 0.06 * t, np.zeros(T), np.full(T, 0.03)],
                  np.maximum(0.0, 0.03 - 0.12 * (t - 1.25)))
    log = make_log(T=T, time=t, surface_distance=d, in_contact=d <= 1e-12)
    np.testing.assert_allclose(touchdown_speeds(log), [0.06, 0.12], rtol=1e-6)
    assert len(touchdown_speeds(make_log(T=T, time=t, surface_distance=d, in_contact=np.zeros(T, bool)))) == 0


def test_aggregate_over_groups():
    T = 121
    clean = np.r_[np.ones(10), np.zeros(T - 10)].astype(int)
    good = trial_metrics(make_log(stains_remaining=clean, cell_wipes=np.array([1, 2])))
    bad = trial_metrics(make_log(stains_remaining=np.ones(T, int)))
    s = aggregate([[good, good], [good, bad]])
    assert s["success_mean"] == pytest.approx(0.75)
    assert s["success_std"] == pytest.approx(0.25)
    assert s["awt"] == pytest.approx(1.5)
    assert s["trials"] == 4 and s["groups"] == 2
    # peak accelerations (m/s^2): the mean over trials of each trial's peak, and their median
    peaks = [replace(good, peak_acc=a) for a in (1.0, 2.0, 9.0)]
    s = aggregate([peaks[:2], peaks[2:]])
    assert s["peak_acc"] == pytest.approx(4.0) and s["peak_acc_median"] == pytest.approx(2.0)
    assert aggregate([[replace(good, peak_acc=float("nan"))]])["peak_acc_median"] is None


def test_failure_mode_splits_stalls_by_contact_after_the_last_removal():
    T = 121
    t = np.arange(T) / 120
    left = np.where(t < 0.25, 8, 3).astype(int)         # 5 cells go at 0.25 s, 3 stay
    on = t >= 0.25                                       # then the tool stays on the surface
    stalled_on = make_log(stains_remaining=left, in_contact=on, meta={"time_budget": 1.0, "n_cells": 8})
    assert last_removal_time(stalled_on) == pytest.approx(t[np.argmax(t >= 0.25)])
    assert failure_mode(stalled_on) == "stalled_on_surface"
    # in contact while wiping, lifted for the rest: off the surface, however long it touched before
    lifted = make_log(stains_remaining=left, in_contact=t < 0.3)
    assert failure_mode(lifted) == "stalled_off_surface"
    unsafe = make_log(stains_remaining=left, in_contact=on, events=[{"kind": "over_force", "time": 0.5, "detail": ""}])
    assert failure_mode(unsafe) == "unsafe"
    assert failure_mode(make_log(stains_remaining=np.where(t < 0.5, 4, 0).astype(int))) == ""
    m = trial_metrics(stalled_on)
    assert (m.cells_initial, m.cells_left, m.failure) == (8, 3, "stalled_on_surface")
    s = aggregate([[m, trial_metrics(lifted)], [trial_metrics(make_log(stains_remaining=np.where(t < 0.5, 8, 0)))]])
    assert s["failures"] == {"unsafe": 0, "stalled_on_surface": 1, "stalled_off_surface": 1}
    assert s["cells_left_median"] == pytest.approx(3.0)
    assert s["cleaned_fraction"] == pytest.approx((5 / 8 + 5 / 8 + 1.0) / 3)


def test_run_log_roundtrip_and_shape_check(tmp_path):
    log = make_log(events=[{"kind": "over_force", "time": 1.0, "detail": "x"}], meta={"task": "wb", "time_budget": 3.0})
    p = log.save(tmp_path / "a.npz")
    back = RunLog.load(p)
    assert back.events == log.events and back.meta == log.meta
    np.testing.assert_array_equal(back.cell_wipes, log.cell_wipes)
    np.testing.assert_array_equal(back.tool_pos, log.tool_pos)
    with pytest.raises(RunLogError):
        make_log(force_gt=np.zeros(5))
    assert back.ref_pos is None and back.ref_quat is None  # not recorded: stays absent
    ref = np.random.default_rng(0).normal(size=(121, 3))
    refq = np.random.default_rng(1).normal(size=(121, 4))
    again = RunLog.load(make_log(ref_pos=ref, ref_quat=refq).save(tmp_path / "b.npz"))
    np.testing.assert_array_equal(again.ref_pos, ref)
    np.testing.assert_array_equal(again.ref_quat, refq)
    with pytest.raises(RunLogError, match="ref_pos"):
        make_log(ref_pos=np.zeros((5, 3)))
    with pytest.raises(RunLogError, match="ref_quat"):
        make_log(ref_quat=np.zeros((121, 3)))
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(RunLogError):
        RunLog.load(tmp_path / "junk.npz")


def test_report_measures_position_sae_from_the_pressed_depth(tmp_path):
    """Two trials in contact at 10 N: one pressed exactly to the tool's compression at the task's
    reference force, one only touching. The plain SAE favours the light touch; the SAE from the
    pressed depth does not."""
    from scp_wbc.eval.report import contact_stats, pressed_depth

    depth = pressed_depth("whiteboard")
    assert 0.003 < depth < 0.015  # the sponge's compression at 10 N
    T = 121
    contact = np.r_[np.zeros(20, bool), np.ones(T - 20, bool)]
    for k, (d, f) in enumerate(((-depth, 10.0), (-0.001, 2.0))):
        make_log(in_contact=contact, surface_distance=np.where(contact, d, 0.03),
                 force_gt=np.where(contact, f, 0.0)).save(tmp_path / "logs" / f"g0_t{k}.npz")
    force, sae = contact_stats(tmp_path, depth)
    assert force == pytest.approx(6.0)
    assert sae == pytest.approx(0.5 * 1e3 * (depth - 0.001))  # (0 + |depth - 1 mm|) / 2
    assert contact_stats(tmp_path / "none", depth) == (None, None)


def test_report_failure_rows_come_from_the_record_or_else_from_a_complete_set_of_logs(tmp_path):
    from scp_wbc.eval.report import failure_stats, task_table

    T = 121
    t = np.arange(T) / 120
    left = np.where(t < 0.25, 10, 4).astype(int)
    make_log(stains_remaining=left, in_contact=t >= 0.2, meta={"time_budget": 1.0, "n_cells": 10}
             ).save(tmp_path / "logs" / "g0_t0.npz")
    make_log(stains_remaining=np.where(t < 0.5, 10, 0).astype(int), meta={"time_budget": 1.0, "n_cells": 10}
             ).save(tmp_path / "logs" / "g0_t1.npz")
    old = {"task": "whiteboard", "method": "scp", "trials": 2, "success_mean": 0.5}  # written before the fields
    share, modes, med = failure_stats(tmp_path, old)
    assert share == pytest.approx((0.6 + 1.0) / 2) and med == pytest.approx(4.0)
    assert modes == {"unsafe": 0, "stalled_on_surface": 1, "stalled_off_surface": 0}
    # a log missing: no rows rather than rows over a part of the trials
    assert failure_stats(tmp_path, dict(old, trials=3)) == (None, None, None)
    new = dict(old, cleaned_fraction=0.25, failures={"stalled_off_surface": 2}, cells_left_median=7.0)
    assert failure_stats(tmp_path, new) == (0.25, {"stalled_off_surface": 2}, 7.0)
    md = task_table("whiteboard", {"scp": (tmp_path, new)})
    assert "| cells removed (%, all trials) | 25.0 |" in md
    assert "| failed trials: stalled on / off the surface, unsafe | 0 / 2 / 0 |" in md
    assert "| cells left by a failed trial (median) | 7 |" in md
    # neither log lifted with cells left: the first stays on, the second never touches
    assert "cleaned in the end / all (from the saved run logs) | 0 / 0 |" in md


def test_aggregate_gives_no_failure_figures_over_a_part_of_the_trials():
    T = 121
    new = trial_metrics(make_log(stains_remaining=np.full(T, 3)))
    old = trial_metrics(make_log(stains_remaining=np.full(T, 3)))
    old.cells_initial = old.cells_left = old.failure = None  # a trial line written before the fields
    s = aggregate([[new, old]])
    assert s["failures"] is None and s["cleaned_fraction"] is None and s["cells_left_median"] is None
    assert aggregate([[new, new]])["failures"] == {"unsafe": 0, "stalled_on_surface": 0, "stalled_off_surface": 2}


def test_lifted_with_cells_left_needs_a_spell_off_the_surface_after_contact_with_cells_left():
    T = 481  # 4 s
    t = np.arange(T) / 120
    left = np.where(t < 3.0, 6, 0).astype(int)  # cleaned at 3 s
    # on 0.5-1 s, off 1-2.5 s (1.5 s, cells left), on again until clean: came back
    back = make_log(T, stains_remaining=left, in_contact=((t >= 0.5) & (t < 1.0)) | (t >= 2.5))
    assert lifted_with_cells_left(back) and success(replace(back, meta={"time_budget": 10.0}))
    # off for 0.5 s only: too short for min_off = 1 s, long enough for 0.4 s
    short = make_log(T, stains_remaining=left, in_contact=((t >= 0.5) & (t < 1.0)) | (t >= 1.5))
    assert not lifted_with_cells_left(short) and lifted_with_cells_left(short, min_off=0.4)
    # the approach before the first contact does not count, nor a lift once clean
    late = make_log(T, stains_remaining=left, in_contact=(t >= 2.0) & (t < 3.1))
    assert not lifted_with_cells_left(late)
    # lifted for good with cells left (to the end of the log)
    gone = make_log(T, stains_remaining=np.full(T, 4), in_contact=(t >= 0.5) & (t < 2.5))
    assert lifted_with_cells_left(gone) and not lifted_with_cells_left(make_log(T))
