"""scp-wbc compare: two evaluations of the same trials, trial by trial."""

import json

import pytest

from scp_wbc.cli import main
from scp_wbc.eval.compare import (CompareError, compare_evaluations, format_comparison, format_overlap, sign_test,
                                  success_overlap)


def _write(d, spec, records, cut_line=False):
    d.mkdir(parents=True)
    (d / "spec.json").write_text(json.dumps(spec))
    lines = [json.dumps(r) for r in records]
    if cut_line:
        lines.append('{"group": 0, "trial": 9, "succ')
    (d / "trials.jsonl").write_text("\n".join(lines) + "\n")


def _rec(g, k, success, cells_left=0, rtf=0.5, sim_time=10.0, unsafe=0):
    return {"group": g, "trial": k, "success": success, "cells_left": cells_left, "rtf": rtf,
            "sim_time": sim_time, "unsafe_events": unsafe, "policy_ms": 100.0 * rtf}


SPEC = {"task": "windscreen", "robot": "iiwa14", "method": "scp", "seed": 0, "time_budget": 60.0,
        "latency": 0.05, "groups": 2, "trials": 3, "method_options": []}


def test_counts_identical_changed_gained_and_lost(tmp_path):
    a = [_rec(0, 0, True), _rec(0, 1, False, 8, sim_time=60.0), _rec(0, 2, True),
         _rec(1, 0, False, 3, sim_time=60.0, unsafe=1), _rec(1, 1, True)]
    b = [_rec(0, 0, True, rtf=0.9),  # the same trial on a faster machine: identical
         _rec(0, 1, True, sim_time=20.0),  # gained
         _rec(0, 2, False, 2, sim_time=60.0),  # lost
         _rec(1, 0, True, sim_time=30.0),  # gained
         _rec(1, 2, True)]  # only in B
    _write(tmp_path / "a", SPEC, a)
    _write(tmp_path / "b", dict(SPEC, method_options=["lift_time=3.0"]), b, cut_line=True)
    c = compare_evaluations(tmp_path / "a", tmp_path / "b")
    assert (c.common, c.only_a, c.only_b) == (4, 1, 1)
    assert (c.identical, c.changed) == (1, 3)
    assert (c.success_a, c.success_b) == (2, 3)
    assert c.gained == [(0, 1), (1, 0)] and c.lost == [(0, 2)]
    assert (c.cells_left_a, c.cells_left_b) == (11, 2)
    assert (c.unsafe_a, c.unsafe_b) == (1, 0)
    assert c.differences == {"method_options": ([], ["lift_time=3.0"])}
    text = format_comparison(c, "a", "b")
    assert "1 identical, 3 changed" in text and "gained 2, lost 1" in text


def test_sign_test_is_exact():
    assert sign_test(0, 0) == 1.0
    assert sign_test(5, 0) == pytest.approx(2 / 32)
    assert sign_test(0, 10) == pytest.approx(2 / 1024)
    assert sign_test(3, 3) == 1.0
    assert sign_test(7, 2) == pytest.approx(2 * (1 + 9 + 36) / 512)


def test_other_trials_are_refused(tmp_path, capsys):
    _write(tmp_path / "a", SPEC, [_rec(0, 0, True)])
    _write(tmp_path / "b", dict(SPEC, seed=1), [_rec(0, 0, True)])
    with pytest.raises(CompareError, match="seed"):
        compare_evaluations(tmp_path / "a", tmp_path / "b")
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "do not hold the same trials" in err[0]
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "missing")]) == 2


def test_cli_json(tmp_path, capsys):
    _write(tmp_path / "a", SPEC, [_rec(0, 0, False, 4, sim_time=60.0)])
    _write(tmp_path / "b", SPEC, [_rec(0, 0, True)])
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["gained"] == [[0, 0]] and out["lost"] == [] and out["p_value"] == 1.0


def test_a_task_file_that_differs_only_in_how_methods_execute_holds_the_same_trials(tmp_path):
    from scp_wbc.paths import resolve_task_file

    text = resolve_task_file("windscreen").read_text()
    assert "  posture: {weight: 0.001, kp: 25.0}\n" in text
    variant = tmp_path / "windscreen-ext.yaml"  # the approach limit with the external torque
    variant.write_text(text.replace("  posture: {weight: 0.001, kp: 25.0}\n",
                                    "  posture: {weight: 0.001, kp: 25.0}\n  approach_limit: {external_torque: true}\n"))
    other = tmp_path / "windscreen-stains.yaml"  # other stains: other trials
    other.write_text(text.replace("count: [1, 3]", "count: [2, 3]"))
    _write(tmp_path / "a", SPEC, [_rec(0, 0, True), _rec(0, 1, True)])
    _write(tmp_path / "b", dict(SPEC, task=str(variant)), [_rec(0, 0, True), _rec(0, 1, False, 5)])
    _write(tmp_path / "c", dict(SPEC, task=str(other)), [_rec(0, 0, True)])
    _write(tmp_path / "d", dict(SPEC, task=str(tmp_path / "gone.yaml")), [_rec(0, 0, True)])
    c = compare_evaluations(tmp_path / "a", tmp_path / "b")
    assert c.common == 2 and c.lost == [(0, 1)]
    assert c.differences["task"] == ("windscreen", str(variant))
    for d in ("c", "d"):  # another stain count; a task file that cannot be read
        with pytest.raises(CompareError, match="task"):
            compare_evaluations(tmp_path / "a", tmp_path / d)
    stiff = tmp_path / "windscreen-acp.yaml"  # ACP's execution settings: the same trials
    stiff.write_text(text + "acp: {tangential_stiffness: 3000.0}\n")
    _write(tmp_path / "e", dict(SPEC, task=str(stiff)), [_rec(0, 0, False, 3)])
    assert compare_evaluations(tmp_path / "a", tmp_path / "e").lost == [(0, 0)]


def test_compare_names_the_settings_the_task_files_gave_each_run(tmp_path):
    """Two runs whose specs agree but whose task file was edited between them differ in what
    ``resolved.json`` records: compare names those settings; a record's ``"method": null`` is the
    method's defaults."""
    from scp_wbc.eval.loop_eval import method_defaults

    for d in ("a", "b"):
        _write(tmp_path / d, SPEC, [_rec(0, 0, True)])
    assert compare_evaluations(tmp_path / "a", tmp_path / "b").differences == {}  # no record: nothing to say
    scp = method_defaults("scp")
    (tmp_path / "a" / "resolved.json").write_text(json.dumps({"controller": {"force": {"kp": 0.3}}, "method": None}))
    (tmp_path / "b" / "resolved.json").write_text(json.dumps({"controller": {"force": {"kp": 0.5}},
                                                             "method": {**scp, "lift_time": 2.0}}))
    c = compare_evaluations(tmp_path / "a", tmp_path / "b")
    assert c.differences == {"controller.force.kp": (0.3, 0.5), "method.lift_time": (scp["lift_time"], 2.0)}
    assert "controller.force.kp: 0.3 -> 0.5" in format_comparison(c, "a", "b")
    (tmp_path / "b" / "resolved.json").write_text("{")
    with pytest.raises(CompareError, match="resolved.json: not valid JSON"):
        compare_evaluations(tmp_path / "a", tmp_path / "b")


def test_overlap_of_three_evaluations(tmp_path, capsys):
    # successes on (0,0) (0,1) (1,0) (1,1); (1,2) is missing in c, so it is not common
    runs = {"a": [True, True, False, False, True], "b": [True, False, True, False, True],
            "c": [True, False, False, False]}
    keys = [(0, 0), (0, 1), (1, 0), (1, 1), (1, 2)]
    for name, ok in runs.items():
        _write(tmp_path / name, dict(SPEC, method=name), [_rec(g, k, s) for (g, k), s in zip(keys, ok)])
    dirs = [str(tmp_path / n) for n in runs]
    o = success_overlap(dirs)
    assert o.common == 4 and o.groups == [0, 1]
    assert o.by_count == [1, 2, 0, 1]  # (1,1) by none; (0,1) and (1,0) by one; (0,0) by all three
    assert o.success == [2, 2, 1]
    assert o.alone == [[(0, 1)], [(1, 0)], []]
    assert o.per_group == [[2, 0], [1, 1], [1, 0]]
    assert "cleaned by 0 .. 3 of them: 1 / 2 / 0 / 1" in format_overlap(o, dirs)
    assert main(["compare", *dirs]) == 0
    out = capsys.readouterr().out
    assert out.count("A = ") == 2 and "1 / 2 / 0 / 1" in out
    assert main(["compare", *dirs, "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert len(js["comparisons"]) == 2 and js["overlap"]["alone"] == [[[0, 1]], [[1, 0]], []]
    _write(tmp_path / "d", dict(SPEC, seed=3), [_rec(0, 0, True)])  # other trials: refused
    with pytest.raises(CompareError, match="seed"):
        success_overlap([*dirs, str(tmp_path / "d")])
    with pytest.raises(CompareError, match="at least two"):
        success_overlap(dirs[:1])


def _log(times, remaining):
    import numpy as np

    from scp_wbc.eval.log import RunLog

    T = len(times)
    return RunLog(time=np.asarray(times, float), q=np.zeros((T, 2)), dq=np.zeros((T, 2)), tau=np.zeros((T, 2)),
                  tool_pos=np.zeros((T, 3)), tool_quat=np.tile([1.0, 0, 0, 0], (T, 1)), force_est=np.zeros(T),
                  force_gt=np.zeros(T), in_contact=np.zeros(T, bool), contact_cmd=np.zeros(T, bool),
                  stroke_id=-np.ones(T, np.int32), stains_remaining=np.asarray(remaining, np.int32),
                  surface_distance=np.zeros(T), ori_error=np.zeros(T), cell_wipes=np.array([1]), events=[],
                  meta={"time_budget": 60.0})


def test_runs_of_other_budgets_compare_at_a_budget_both_ran(tmp_path, capsys):
    """``--budget S``: a 60-s run is taken as it stood at 40 s against a 40-s run of the same
    trials: a board cleaned after 40 s is not cleaned there, its cells left come from its run log."""
    from scp_wbc.eval.compare import outcome_at

    short = dict(SPEC, time_budget=None, task="whiteboard")  # the whiteboard's own budget: 40 s
    long = dict(short, time_budget=60.0)
    a = [_rec(0, 0, True, sim_time=30.0), _rec(0, 1, False, 6, sim_time=40.0), _rec(0, 2, False, 9, sim_time=40.0)]
    b = [_rec(0, 0, True, sim_time=30.0), _rec(0, 1, True, sim_time=52.5), _rec(0, 2, False, 2, sim_time=60.0)]
    _write(tmp_path / "a", short, a)
    _write(tmp_path / "b", long, b)
    (tmp_path / "b" / "logs").mkdir()
    _log([0.0, 20.0, 39.9, 40.1, 52.5], [30, 12, 6, 5, 0]).save(tmp_path / "b" / "logs" / "g0_t1.npz")
    with pytest.raises(CompareError, match=r"time_budget.*--budget S"):
        compare_evaluations(tmp_path / "a", tmp_path / "b")
    with pytest.raises(CompareError, match="longer than a run"):
        compare_evaluations(tmp_path / "a", tmp_path / "b", budget=50.0)
    c = compare_evaluations(tmp_path / "a", tmp_path / "b", budget=40.0)
    assert (c.success_a, c.success_b, c.gained, c.lost) == (1, 1, [], [])
    assert c.differences == {"time_budget": (None, 60.0)} and c.budget == 40.0
    assert c.identical == 2  # 0/1 stood at 6 cells at 40 s in both; 0/2 has no log: its cells are unknown
    assert c.cells_left_a == 15 and c.cells_left_b is None
    assert outcome_at(b[1], 40.0, tmp_path / "b" / "logs" / "g0_t1.npz").cells_left == 6
    assert outcome_at(b[1], 55.0).success and outcome_at(b[2], 40.0).cells_left is None
    at60 = compare_evaluations(tmp_path / "b", tmp_path / "b", budget=60.0)
    assert at60.success_a == 2 and at60.cells_left_a == 2
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--budget", "40", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["budget"] == 40.0
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--budget", "40"]) == 0
    text = capsys.readouterr().out
    assert "every trial as it stood 40 s into it" in text and "B n/a (n/a: a trial ran past" in text
    from scp_wbc.eval.compare import success_overlap

    assert success_overlap([tmp_path / "a", tmp_path / "b", tmp_path / "b"], budget=40.0).by_count == [2, 0, 0, 1]
    assert success_overlap([tmp_path / "b", tmp_path / "b"], budget=60.0).success == [2, 2]
    # the task's budget named in the spec is the same budget as none named
    _write(tmp_path / "c", dict(short, time_budget=40.0), a)
    assert compare_evaluations(tmp_path / "a", tmp_path / "c").identical == 3
