"""scp-wbc robustness: each method variant's trials in each world, on the trials all share."""

import json
import logging
from pathlib import Path

import pytest

from scp_wbc.cli import main
from scp_wbc.eval.compare import CompareError, sign_test
from scp_wbc.eval.robustness import (AS_DEMONSTRATED, find_evaluations, load_evaluation, robustness_markdown,
                                     robustness_matrices, variant_label, world_label)

SPEC = {"task": "windscreen", "robot": "iiwa14", "method": "scp", "seed": 0, "time_budget": None,
        "latency": 0.05, "groups": 5, "trials": 2, "method_options": [], "controller_options": [],
        "contact_frame": "tool", "checkpoint": "checkpoints/windscreen-iiwa14.pt", "disturbances": {}}
MOVED = {"surface_offset": 0.005, "surface_tilt_deg": 2.0}
NOISE_PUSH = {"torque_noise_std": 0.5, "push_force": [0.0, 20.0, 0.0]}


def _write(d, successes, cells=None, unsafe=(), **spec):
    """An evaluation directory whose trial (g, k) succeeded where ``successes[(g, k)]``."""
    d.mkdir(parents=True)
    (d / "spec.json").write_text(json.dumps(dict(SPEC, **spec)))
    lines = []
    for (g, k), ok in successes.items():
        left = 0 if ok else (cells or {}).get((g, k), 5)
        lines.append(json.dumps({"group": g, "trial": k, "success": ok, "cells_left": left,
                                 "unsafe_events": int((g, k) in unsafe)}))
    (d / "trials.jsonl").write_text("\n".join(lines) + "\n")


def _trials(pattern, groups=2, trials=2):
    """{(g, k): bool} from a string of 0/1 over groups x trials, row-major."""
    keys = [(g, k) for g in range(groups) for k in range(trials)]
    return {key: c == "1" for key, c in zip(keys, pattern)}


def test_world_and_variant_labels():
    assert world_label({}) == AS_DEMONSTRATED
    assert world_label(MOVED) == "moved 5 mm + tilted 2 deg"
    assert world_label(NOISE_PUSH) == "torque noise 0.5 N m + push (0, 20, 0) N"
    assert world_label({"surface_shift": [0.0, 0.01, 0.0], "gravity": 1}) == "shifted (0, 10, 0) mm + gravity=1"
    assert variant_label(SPEC) == "SCP"
    assert variant_label(dict(SPEC, method_options=["reregister=false"])) == "SCP reregister=false"
    assert variant_label(dict(SPEC, method="acp", checkpoint="other/ws.pt", contact_frame="reference")) \
        == "ACP contact_frame=reference checkpoint=other/ws.pt"
    assert variant_label(dict(SPEC, inference_steps=50)) == "SCP inference_steps=50"
    assert variant_label(dict(SPEC, inference_steps=None)) == "SCP"
    assert variant_label(dict(SPEC, inference_steps=50, action_horizon=4)) == "SCP inference_steps=50 action_horizon=4"
    # two policies of one file name stay apart; the task's default, given absolute, is no option
    a = variant_label(dict(SPEC, checkpoint=str(Path.cwd() / "runs" / "a" / "whiteboard-iiwa14.pt")))
    b = variant_label(dict(SPEC, checkpoint="runs/b/whiteboard-iiwa14.pt"))
    assert a == "SCP checkpoint=runs/a/whiteboard-iiwa14.pt" and b == "SCP checkpoint=runs/b/whiteboard-iiwa14.pt"
    assert variant_label(dict(SPEC, checkpoint=str(Path.cwd() / "checkpoints" / "windscreen-iiwa14.pt"))) == "SCP"


def test_cells_count_the_common_trials_and_compare_with_the_same_variant_as_demonstrated(tmp_path):
    # SCP as demonstrated ran 3 trials per group; every other evaluation 2: the cells use those 4
    _write(tmp_path / "scp", _trials("110100", trials=3))  # (0,0) (0,1) ok, (0,2) fails, (1,0) ok, (1,1) (1,2) fail
    _write(tmp_path / "scp-moved", _trials("0111"), cells={(0, 0): 40}, disturbances=MOVED)
    _write(tmp_path / "scp-noreg-moved", _trials("1111"), disturbances=MOVED, method_options=["reregister=false"])
    _write(tmp_path / "acp", _trials("0010"), unsafe={(0, 0), (1, 1)}, method="acp")
    _write(tmp_path / "acp-push", _trials("0000"), disturbances=NOISE_PUSH, method="acp")
    (m,) = robustness_matrices(find_evaluations([tmp_path]))
    assert m.task == "windscreen" and m.keys == [(0, 0), (0, 1), (1, 0), (1, 1)]
    assert m.worlds == [AS_DEMONSTRATED, "moved 5 mm + tilted 2 deg", "torque noise 0.5 N m + push (0, 20, 0) N"]
    assert m.variants == ["ACP", "SCP", "SCP reregister=false"]
    base = m.cells[(AS_DEMONSTRATED, "SCP")]
    assert (base.cleaned, base.trials, base.cells_left, base.gained, base.p_value) == (3, 4, 5, None, None)
    moved = m.cells[("moved 5 mm + tilted 2 deg", "SCP")]
    # SCP: 1110 as demonstrated -> 0111 moved: (0,0) lost, (1,1) gained
    assert (moved.cleaned, moved.gained, moved.lost, moved.cells_left) == (3, 1, 1, 40)
    assert moved.p_value == sign_test(1, 1)
    acp = m.cells[(AS_DEMONSTRATED, "ACP")]
    assert (acp.cleaned, acp.unsafe, acp.cells_left) == (1, 2, 15)
    push = m.cells[("torque noise 0.5 N m + push (0, 20, 0) N", "ACP")]
    assert (push.cleaned, push.gained, push.lost) == (0, 0, 1)
    # the variant never run as demonstrated has no comparison
    noreg = m.cells[("moved 5 mm + tilted 2 deg", "SCP reregister=false")]
    assert (noreg.cleaned, noreg.gained, noreg.lost) == (4, None, None)
    assert (AS_DEMONSTRATED, "SCP reregister=false") not in m.cells
    md = robustness_markdown([m])
    assert "### windscreen (4 trials)" in md
    assert "| moved 5 mm + tilted 2 deg | -- | 3 [40] (+1 / -1, p = 1.00) | 4 [0] |" in md
    assert "| as demonstrated | 1, 2 unsafe [15] | 3 [5] | -- |" in md


def test_tasks_get_their_own_tables_in_task_order(tmp_path):
    _write(tmp_path / "w", _trials("1111"))
    _write(tmp_path / "b", _trials("10"), task="whiteboard", checkpoint="checkpoints/whiteboard-iiwa14.pt",
           trials=1)
    ms = robustness_matrices(find_evaluations([tmp_path / "w", tmp_path / "b"]))
    assert [(m.task, len(m.keys), m.variants) for m in ms] == [("whiteboard", 2, ["SCP"]), ("windscreen", 4, ["SCP"])]


def test_ambiguous_or_unrelated_evaluations_are_refused(tmp_path, caplog):
    _write(tmp_path / "a", _trials("1111"))
    _write(tmp_path / "b", _trials("0000"))
    with pytest.raises(CompareError, match="two evaluations"):
        robustness_matrices(find_evaluations([tmp_path]))
    _write(tmp_path / "seed1", _trials("0000"), seed=1, disturbances=MOVED)
    with pytest.raises(CompareError, match="seed"):
        robustness_matrices(find_evaluations([tmp_path / "a", tmp_path / "seed1"]))
    _write(tmp_path / "late", {(4, 0): True}, disturbances=MOVED)
    with pytest.raises(CompareError, match="no trial in common"):
        robustness_matrices(find_evaluations([tmp_path / "a", tmp_path / "late"]))
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "spec.json").write_text(json.dumps(SPEC))
    with pytest.raises(CompareError, match="trials.jsonl"):
        load_evaluation(tmp_path / "empty")
    # an evaluation still starting is left out of a search, with a warning
    with caplog.at_level(logging.WARNING, logger="scp_wbc.eval.robustness"):
        assert [e.path for e in find_evaluations([tmp_path / "a", tmp_path / "empty"])] == [tmp_path / "a"]
    assert "no finished trial yet" in caplog.text
    with pytest.raises(FileNotFoundError, match="no evaluation"):
        find_evaluations([tmp_path / "empty"])
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "spec.json").write_text("{not json")
    with pytest.raises(CompareError, match="not valid JSON"):
        find_evaluations([tmp_path / "bad"])
    (tmp_path / "none").mkdir()
    with pytest.raises(FileNotFoundError, match="no evaluation"):
        find_evaluations([tmp_path / "none"])


def test_cli_writes_markdown_and_json(tmp_path, capsys):
    _write(tmp_path / "e" / "scp", _trials("1011"))
    _write(tmp_path / "e" / "scp-moved", _trials("0011"), disturbances=MOVED)
    out = tmp_path / "report" / "robustness.md"
    assert main(["robustness", str(tmp_path / "e"), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| moved 5 mm + tilted 2 deg | 2 [10] (+0 / -1, p = 1.00) |" in printed
    assert out.read_text() in printed
    assert main(["robustness", str(tmp_path / "e"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    (task,) = data["tasks"]
    cells = {c["world"]: c for c in task["cells"]}
    assert cells["moved 5 mm + tilted 2 deg"]["lost"] == 1 and cells[AS_DEMONSTRATED]["cleaned"] == 3
    assert main(["robustness", str(tmp_path / "missing")]) == 2


def test_report_gives_a_method_run_with_options_its_own_column(tmp_path, capsys):
    def rec(options, success, checkpoint="checkpoints/windscreen-iiwa14.pt", steps=None, horizon=None):
        return {"task": "windscreen", "robot": "iiwa14", "method": "scp", "success_mean": success,
                "success_std": 0.0, "trials": 2,
                "config": {"method_options": options, "disturbances": {}, "checkpoint": checkpoint,
                           "inference_steps": steps, "action_horizon": horizon}}

    for name, r in (("scp", rec([], 0.5)), ("noreg", rec(["reregister=false"], 1.0)),
                    ("other", rec([], 0.25, "runs/t/windscreen-iiwa14.pt")), ("ddim", rec([], 0.75, steps=50)),
                    ("ta4", rec([], 0.0, horizon=4))):
        (tmp_path / "e" / name).mkdir(parents=True)
        (tmp_path / "e" / name / "results.json").write_text(json.dumps([r]))
    assert main(["report", "--results", str(tmp_path / "e"), "--out", str(tmp_path / "r")]) == 0
    table = (tmp_path / "r" / "table_windscreen.md").read_text().splitlines()
    assert table[2] == ("| | **SCP** | SCP action_horizon=4 | SCP checkpoint=runs/t/windscreen-iiwa14.pt "
                        "| SCP inference_steps=50 | SCP reregister=false |")
    assert table[4] == ("| Succ $\\uparrow$ | 0.50 $\\pm$ 0.00 | 0.00 $\\pm$ 0.00 | 0.25 $\\pm$ 0.00 "
                        "| 0.75 $\\pm$ 0.00 | 1.00 $\\pm$ 0.00 |")
    # one checkpoint for all (another than the task's): no column names it
    (tmp_path / "o" / "scp").mkdir(parents=True)
    (tmp_path / "o" / "scp" / "results.json").write_text(json.dumps([rec([], 0.25, "runs/t/windscreen-iiwa14.pt")]))
    assert main(["report", "--results", str(tmp_path / "o"), "--out", str(tmp_path / "r1")]) == 0
    assert (tmp_path / "r1" / "table_windscreen.md").read_text().splitlines()[2] == "| | **SCP** |"
    # the same column twice is refused, not one of them silently dropped
    (tmp_path / "e" / "again").mkdir()
    (tmp_path / "e" / "again" / "results.json").write_text(json.dumps([rec([], 0.0)]))
    capsys.readouterr()
    assert main(["report", "--results", str(tmp_path / "e"), "--out", str(tmp_path / "r2")]) == 2
    assert "two evaluations" in capsys.readouterr().err


def test_report_labels_columns_by_the_settings_their_task_files_gave(tmp_path, capsys):
    """Two evaluations of one method with the same options share a column only when their
    ``resolved.json`` agree; where they differ the column names the differing setting."""
    from scp_wbc.eval.loop_eval import resolved_controller, resolved_method

    controller = json.loads(json.dumps(resolved_controller("freeform", []), default=float))
    method = json.loads(json.dumps(resolved_method("freeform", "acp", []), default=float))
    assert method["tangential_stiffness"] == 3000.0  # the free-form task file's

    def write(name, success, resolved):
        d = tmp_path / "e" / name
        d.mkdir(parents=True)
        (d / "results.json").write_text(json.dumps([{
            "task": "freeform", "robot": "iiwa14", "method": "acp", "success_mean": success, "success_std": 0.0,
            "trials": 2, "config": {"method_options": [], "disturbances": {},
                                    "checkpoint": "checkpoints/freeform-iiwa14.pt"}}]))
        if resolved is not None:
            (d / "resolved.json").write_text(json.dumps(resolved))

    write("now", 0.5, {"controller": controller, "method": method})
    write("old", 0.25, {"controller": controller, "method": None})  # before ACP had a config: its defaults
    assert main(["report", "--results", str(tmp_path / "e"), "--out", str(tmp_path / "r")]) == 0
    table = (tmp_path / "r" / "table_freeform.md").read_text().splitlines()
    assert table[2] == "| | ACP tangential_stiffness=1500.0 | ACP tangential_stiffness=3000.0 |"
    assert table[4].startswith("| Succ $\\uparrow$ | 0.25 $\\pm$ 0.00 | 0.50 $\\pm$ 0.00 |")
    # the same settings twice, or one evaluation without a record, is refused
    write("again", 0.0, {"controller": controller, "method": method})
    capsys.readouterr()
    assert main(["report", "--results", str(tmp_path / "e"), "--out", str(tmp_path / "r2")]) == 2
    assert "with the same settings" in capsys.readouterr().err
    (tmp_path / "e" / "again" / "resolved.json").unlink()
    assert main(["report", "--results", str(tmp_path / "e"), "--out", str(tmp_path / "r3")]) == 2
    assert "not told apart (one has no resolved.json)" in capsys.readouterr().err
