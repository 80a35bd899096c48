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


def test_a_task_file_that_differs_only_in_the_controller_holds_the_same_trials(tmp_path):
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
