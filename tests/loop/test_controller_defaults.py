"""Revisions of the controller defaults: what an evaluation recorded under an earlier one runs with."""

import json

import pytest

from scp_wbc.config import ConfigError
from scp_wbc.control import CONTROLLER_DEFAULTS, ControllerConfig, defaults_options
from scp_wbc.eval.loop_eval import EvalSpec, evaluate, load_spec, resolved_controller

_SPEC = {"task": "whiteboard", "robot": "iiwa14", "method": "expert", "groups": 1, "trials": 1, "seed": 0,
         "checkpoint": None, "demos": None, "ee_frame": None, "time_budget": 0.2, "latency": "measured",
         "workers": 1, "keep_logs_per_group": 0, "save_all_logs": False, "disturbances": {},
         "method_options": []}


def test_each_revision_names_the_options_that_restore_it():
    assert CONTROLLER_DEFAULTS == 3 and EvalSpec("t", "r", "m").controller_defaults == CONTROLLER_DEFAULTS
    assert defaults_options(CONTROLLER_DEFAULTS) == []
    assert defaults_options(1) == ["force.friction_compensation=0", "impedance.rotate_stiffness=false"]
    assert defaults_options(2) == ["impedance.rotate_stiffness=false"]
    assert ControllerConfig().force.friction_compensation == 1.0 and ControllerConfig().impedance.rotate_stiffness
    with pytest.raises(ConfigError, match="revision 7"):
        defaults_options(7)


@pytest.mark.parametrize("era", ["before the contact frame", "before the revision key"])
def test_an_old_spec_runs_with_the_defaults_it_was_written_under(tmp_path, era):
    spec = dict(_SPEC)
    if era == "before the revision key":
        spec.update(contact_frame="tool", controller_options=[])
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    old = load_spec(tmp_path)
    assert old.controller_defaults == 1
    options = old.effective_controller_options()
    assert options[0] == "force.friction_compensation=0"
    assert ("normal_alignment.follow_reference=false" in options) == (era == "before the contact frame")
    cfg = resolved_controller(old.task, options)
    assert cfg["force"]["friction_compensation"] == 0.0 and cfg["impedance"]["rotate_stiffness"] is False
    today = resolved_controller("whiteboard", [])
    assert today["force"]["friction_compensation"] == 1.0 and today["impedance"]["rotate_stiffness"] is True


def test_a_revision_2_spec_runs_with_the_diagonal_stiffness(tmp_path):
    """Written before the impedance law rotated a tool-frame stiffness as a whole (ACP's windscreen
    and free-form evaluations before it): it replays and resumes with ``impedance.rotate_stiffness``
    off and today's friction feed-forward."""
    spec = dict(_SPEC, method="acp", contact_frame="tool", controller_options=[], controller_defaults=2)
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    old = load_spec(tmp_path)
    assert old.effective_controller_options() == ["impedance.rotate_stiffness=false"]
    cfg = resolved_controller(old.task, old.effective_controller_options())
    assert cfg["impedance"]["rotate_stiffness"] is False and cfg["force"]["friction_compensation"] == 1.0


def test_a_resume_compares_the_controller_not_its_spelling(tmp_path):
    spec = dict(_SPEC, contact_frame="tool", controller_options=[])
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    base = dict(task="whiteboard", robot="iiwa14", method="expert", groups=1, trials=1, time_budget=0.2,
                keep_logs_per_group=0)
    with pytest.raises(ValueError, match="revision 1"):  # today's defaults: another controller
        evaluate(EvalSpec(**base), tmp_path, progress=False)
    assert not (tmp_path / "trials.jsonl").exists()
    with pytest.raises(ValueError, match="revision 1"):  # revision 1's friction, today's impedance law
        evaluate(EvalSpec(**base, controller_options=["force.friction_compensation=0"]), tmp_path, progress=False)
    restore = ["impedance.rotate_stiffness=false", "force.friction_compensation=0"]  # in any order
    rec = evaluate(EvalSpec(**base, controller_options=restore), tmp_path, progress=False)
    assert rec["config"]["controller_defaults"] == 3
    assert len((tmp_path / "trials.jsonl").read_text().splitlines()) == 1
    now = load_spec(tmp_path)
    assert (now.controller_defaults, now.controller_options) == (3, restore)
    with pytest.raises(ValueError, match="revision 3"):
        evaluate(EvalSpec(**base), tmp_path, progress=False)
