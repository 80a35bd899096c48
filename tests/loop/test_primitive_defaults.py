"""Revisions of the primitive defaults: what an evaluation recorded under an earlier one runs with."""

import json
from pathlib import Path

import pytest

from scp_wbc.config import ConfigError
from scp_wbc.control import CONTROLLER_DEFAULTS
from scp_wbc.eval.episode import load_setup, method_config, method_kwargs
from scp_wbc.eval.loop_eval import EvalSpec, evaluate, load_spec, resolved_method
from scp_wbc.methods.mdp import MDPConfig, MDPMethod
from scp_wbc.methods.primitive import PRIMITIVE_DEFAULTS, PrimitiveConfig, primitive_defaults_options
from scp_wbc.methods.registry import make_method

_SPEC = {"task": "whiteboard", "robot": "iiwa14", "groups": 1, "trials": 1, "seed": 0,
         "checkpoint": None, "demos": None, "ee_frame": None, "time_budget": 0.2, "latency": "measured",
         "workers": 1, "keep_logs_per_group": 0, "save_all_logs": False, "disturbances": {},
         "method_options": [], "contact_frame": "tool", "controller_options": [],
         "controller_defaults": CONTROLLER_DEFAULTS}  # today's controller: these tests are about the primitive


def test_each_revision_names_the_options_that_restore_it():
    assert PRIMITIVE_DEFAULTS == 4 and EvalSpec("t", "r", "m").primitive_defaults == PRIMITIVE_DEFAULTS
    assert PrimitiveConfig().max_accel is None
    for method in ("scp", "mdp"):
        assert primitive_defaults_options(1, method) == ["primitive.max_accel=null"]
        assert primitive_defaults_options(2, method) == ["primitive.max_accel=3.0"]
        assert primitive_defaults_options(3, method) == ["primitive.max_accel=null"]
        assert primitive_defaults_options(4, method) == []
    for method in ("dp", "acp", "expert"):  # no primitive: nothing to restore
        assert primitive_defaults_options(2, method) == []
    with pytest.raises(ValueError, match="revision 9"):
        primitive_defaults_options(9, "scp")


@pytest.mark.parametrize("method", ["scp", "mdp"])
@pytest.mark.parametrize("revision, limit", [(None, None), (2, 3.0), (3, None), (4, "task")])
def test_a_spec_runs_with_the_bend_limit_of_its_revision(tmp_path, method, revision, limit):
    """Under revision 4 the whiteboard's task file sets SCP's bend limit (4.5 m/s^2); MDP takes
    no task section, and the other tasks set none."""
    spec = dict(_SPEC, method=method)
    if revision is not None:  # None: written before the key
        spec["primitive_defaults"] = revision
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    old = load_spec(tmp_path)
    assert old.primitive_defaults == (revision or 1)
    today = 4.5 if method == "scp" else None
    expected = today if limit == "task" else limit
    assert resolved_method("whiteboard", method, old.effective_method_options())["primitive"]["max_accel"] == expected
    assert resolved_method("whiteboard", method, [])["primitive"]["max_accel"] == today
    for task in ("freeform", "windscreen"):
        assert resolved_method(task, method, [])["primitive"]["max_accel"] is None
    assert resolved_method("whiteboard", "dp", []) is None


def test_mdp_takes_primitive_options_and_checks_them():
    cfg = method_config("mdp", ["primitive.max_accel=null", "primitive.max_speed=0.3"])
    assert isinstance(cfg, MDPConfig) and cfg.primitive.max_accel is None and cfg.primitive.max_speed == 0.3
    assert method_config("mdp", []).primitive == PrimitiveConfig()
    for bad, key in (("primitive.max_accel=0", "max_accel"), ("primitive.max_acel=1", "max_acel"),
                     ("primitive.timing=fast", "timing"), ("free_distance=[0.01,0.05]", "free_distance")):
        with pytest.raises(ConfigError, match=key):
            method_config("mdp", [bad])
    with pytest.raises(ConfigError, match="primitive.max_accel"):
        method_config("scp", ["primitive.max_accel=-1"])


def test_the_mdp_method_gets_its_configured_primitive():
    setup = load_setup("whiteboard", "iiwa14", "mdp", method_options=["primitive.max_accel=0.7"])
    method = make_method("mdp", **method_kwargs(setup))
    assert isinstance(method, MDPMethod) and method.primitive.max_accel == 0.7


def test_a_resume_compares_the_method_not_its_spelling(tmp_path):
    (tmp_path / "spec.json").write_text(json.dumps(dict(_SPEC, method="mdp", primitive_defaults=2)))
    base = dict(task="whiteboard", robot="iiwa14", method="mdp", groups=1, trials=1, time_budget=0.2,
                keep_logs_per_group=0)
    with pytest.raises(ValueError, match="primitive defaults of revision 2"):  # today's: another method
        evaluate(EvalSpec(**base), tmp_path, progress=False)
    assert not (tmp_path / "trials.jsonl").exists()
    rec = evaluate(EvalSpec(**base, method_options=["primitive.max_accel=3"]), tmp_path, progress=False)
    assert rec["config"]["primitive_defaults"] == 4
    assert rec["config"]["method_options"] == ["primitive.max_accel=3"]
    assert len((tmp_path / "trials.jsonl").read_text().splitlines()) == 1
    now = load_spec(tmp_path)
    assert (now.primitive_defaults, now.effective_method_options()) == (4, ["primitive.max_accel=3"])
    with pytest.raises(ValueError, match="primitive defaults of revision 4"):
        evaluate(EvalSpec(**base), tmp_path, progress=False)
    # a spec from before the key ran without the limit, as today's default does: the same method
    old = tmp_path / "old"
    old.mkdir()
    (old / "spec.json").write_text(json.dumps(dict(_SPEC, method="mdp")))
    assert evaluate(EvalSpec(**base), old, progress=False)["config"]["primitive_defaults"] == 4


def test_a_task_file_edited_between_two_runs_of_an_evaluation_is_refused(tmp_path):
    """``resolved.json`` records the controller and method configs the task file gave; a resume
    after its ``scp:`` or ``controller:`` section changed fails before any trial runs, and goes
    on once the file is back."""
    text = (Path(__file__).resolve().parents[2] / "tasks" / "whiteboard.yaml").read_text()
    assert "primitive: {max_accel: 4.5}" in text and "posture: {weight: 0.001," in text
    task = tmp_path / "whiteboard.yaml"
    task.write_text(text)
    base = dict(task=str(task), robot="iiwa14", method="scp", groups=1, trials=1, time_budget=0.2,
                keep_logs_per_group=0)
    out = tmp_path / "ev"
    evaluate(EvalSpec(**base), out, progress=False)
    lines = out / "trials.jsonl"
    resolved = json.loads((out / "resolved.json").read_text())
    assert resolved["method"]["primitive"]["max_accel"] == 4.5 and resolved["controller"]["posture"]["weight"] == 0.001
    more = EvalSpec(**dict(base, trials=2))
    for edit, which in (("primitive: {max_accel: 3.0}", "method"), ("posture: {weight: 0.002,", "controller")):
        old = "primitive: {max_accel: 4.5}" if which == "method" else "posture: {weight: 0.001,"
        task.write_text(text.replace(old, edit))
        with pytest.raises(ValueError, match=f"another {which} configuration"):
            evaluate(more, out, progress=False)
        assert len(lines.read_text().splitlines()) == 1
    task.write_text(text)
    evaluate(more, out, progress=False)
    assert len(lines.read_text().splitlines()) == 2
    (out / "resolved.json").write_text("{")
    with pytest.raises(ValueError, match="resolved.json: not valid JSON"):
        evaluate(more, out, progress=False)


def test_a_record_from_before_a_method_had_a_config_stands_for_its_defaults(tmp_path):
    """ACP took no config before ``ACPConfig``: its evaluations recorded ``"method": null`` and
    ran with the defaults, so they resume; a task section that changes ACP is still a change."""
    from scp_wbc.eval.loop_eval import method_defaults, resolved_changes, resolved_controller

    path = tmp_path / "resolved.json"
    assert resolved_changes(path, {"method": None}, "acp") is None  # no record
    controller = resolved_controller("windscreen", [])
    path.write_text(json.dumps({"controller": controller, "method": None}))
    assert method_defaults("acp") == {"tangential_stiffness": 1500.0, "rotational_stiffness": 60.0,
                                      "max_offset": 0.05}
    assert method_defaults("dp") is None
    today = {"controller": controller, "method": resolved_method("windscreen", "acp", [])}
    assert resolved_changes(path, today, "acp") == []
    stiff = {"controller": controller, "method": resolved_method("windscreen", "acp", ["tangential_stiffness=3000"])}
    assert resolved_changes(path, stiff, "acp") == ["method"]
    assert resolved_changes(path, {"controller": controller, "method": None}, "dp") == []
    # the free-form task file's acp: section is such a change for a record made before it
    free = {"controller": resolved_controller("freeform", []), "method": resolved_method("freeform", "acp", [])}
    assert free["method"]["tangential_stiffness"] == 3000.0
    path.write_text(json.dumps({"controller": free["controller"], "method": None}))
    assert resolved_changes(path, free, "acp") == ["method"]


def test_run_from_eval_restores_the_recorded_settings_after_a_task_file_edit(tmp_path, capsys):
    """A re-run after the task file was edited says which section differs from ``resolved.json``,
    restores the recorded setting and repeats the trial; ``--current-config`` plays today's and does
    not claim a repeat."""
    from scp_wbc.cli import main

    text = (Path(__file__).resolve().parents[2] / "tasks" / "whiteboard.yaml").read_text()
    task = tmp_path / "whiteboard.yaml"
    task.write_text(text)
    ev = tmp_path / "ev"
    assert main(["eval", "--task", str(task), "--method", "expert", "--closed-loop", "--groups", "1", "--trials",
                 "1", "--time-budget", "0.3", "--latency", "0.05", "--out", str(ev), "--no-progress"]) == 0
    capsys.readouterr()
    again = ["run", "--from-eval", str(ev), "--trial", "0", "0", "--no-replay", "--out", str(tmp_path / "r")]
    assert main(again) == 0
    out = capsys.readouterr().out
    assert "note:" not in out and "same outcome as the evaluation's record" in out
    task.write_text(text.replace("posture: {weight: 0.001,", "posture: {weight: 0.002,"))
    assert main(again) == 0
    out = capsys.readouterr().out
    assert "another controller configuration than" in out and "resolved.json" in out
    assert "restores the recorded settings (--controller-option posture.weight=0.001)" in out
    assert "left at today's value" not in out and "same outcome as the evaluation's record" in out
    assert main(again + ["--current-config"]) == 0
    out = capsys.readouterr().out
    assert "plays today's (--current-config)" in out
    assert "without today's controller configuration" in out and "same outcome" not in out
    assert main(["run", "--current-config", "--no-replay"]) == 2
    assert "go together" in capsys.readouterr().err
    (ev / "resolved.json").write_text("{")
    assert main(again) == 2
    assert "not valid JSON" in capsys.readouterr().err


def test_recorded_options_name_what_cannot_be_restored(tmp_path):
    """Each recorded setting that differs comes back as an option; one today's config lacks, or a
    recorded value it refuses, is named and left at today's value."""
    from scp_wbc.eval.loop_eval import recorded_options, resolved_controller, resolved_method

    task = "whiteboard"
    now = {"controller": resolved_controller(task, []), "method": resolved_method(task, "scp", [])}
    rec = json.loads(json.dumps(now, default=float))
    rec["controller"]["posture"]["weight"] = 0.004
    rec["controller"]["gone_setting"] = 1.0
    rec["controller"]["force"]["kp"] = -1.0
    key = next(k for k, v in rec["method"].items() if isinstance(v, float))
    rec["method"][key] = 2.0 * (rec["method"][key] or 1.0)
    path = tmp_path / "resolved.json"
    path.write_text(json.dumps(rec))
    back = recorded_options(path, task, "scp", [], [])
    assert back.controller_options == ["posture.weight=0.004"]
    assert back.method_options == [f"{key}={json.dumps(rec['method'][key])}"]
    assert back.unrestored == ["controller.force.kp", "controller.gone_setting"]
    assert recorded_options(tmp_path / "none.json", task, "scp", [], []) is None
    same = recorded_options(path, task, "scp", ["posture.weight=0.004"], [f"{key}={rec['method'][key]}"])
    assert same.controller_options == [] and same.method_options == []


def _record_without(tmp_path: Path, task: str, method: str, dotted: str) -> tuple[dict, dict, Path]:
    """Today's resolved configuration of ``method`` on ``task``, and a ``resolved.json`` in
    ``tmp_path`` that records it without the dotted key (``controller.KEY`` or ``method.KEY``), as
    written before that key existed: ``(today, record, path)``."""
    from scp_wbc.eval.loop_eval import resolved_controller

    now = {"controller": resolved_controller(task, []), "method": resolved_method(task, method, [])}
    rec = json.loads(json.dumps(now, default=float))
    *parents, leaf = dotted.split(".")
    node = rec
    for name in parents:
        node = node[name]
    del node[leaf]
    path = tmp_path / "resolved.json"
    path.write_text(json.dumps(rec))
    return now, rec, path


def test_a_record_from_before_a_controller_key_reads_as_it_ran(tmp_path):
    """A ``resolved.json`` written before ``limits.working_range`` existed ran with the working
    range (today's default): it resumes and repeats with nothing to restore. One written before
    ``impedance.rotate_stiffness`` ran with the diagonal law, which a re-run restores."""
    from scp_wbc.eval.loop_eval import recorded_options, resolved_changes

    task = "windscreen"
    now, rec, path = _record_without(tmp_path, task, "scp", "controller.limits.working_range")
    assert resolved_changes(path, now, "scp") == []
    back = recorded_options(path, task, "scp", [], [])
    assert back.controller_options == [] and back.unrestored == []
    del rec["controller"]["impedance"]["rotate_stiffness"]
    path.write_text(json.dumps(rec))
    assert resolved_changes(path, now, "scp") == ["controller"]
    back = recorded_options(path, task, "scp", [], [])
    assert back.controller_options == ["impedance.rotate_stiffness=false"] and back.unrestored == []


#: The keys of the controller block when evaluations began to record ``resolved.json``.
_KEYS_AT_FIRST_RECORD = (
    "approach_limit.active", "approach_limit.approach_decel", "approach_limit.brake_time",
    "approach_limit.contact_force", "approach_limit.external_torque", "approach_limit.force_limit",
    "approach_limit.touch_speed", "backend", "compensate_joint_damping", "damping.active", "damping.kd",
    "damping.weight", "estimator.force_only", "estimator.gain", "estimator.model_joint_damping",
    "estimator.pinv_damping", "estimator.retare_max_force", "estimator.tare_on_contact", "fallback_damping",
    "force.active", "force.contact_threshold", "force.force_ref", "force.friction_compensation",
    "force.friction_max", "force.integral_limit", "force.ki", "force.kp", "force.leak", "force.max_force",
    "force.normal_damping", "frame.active", "frame.frame", "frame.kd_orientation", "frame.kd_position",
    "frame.kp_orientation", "frame.kp_position", "frame.mask", "frame.max_angular_speed",
    "frame.max_linear_speed", "frame.weight_normal", "frame.weight_orientation", "frame.weight_tangential",
    "impedance.damping_ratio", "impedance.enforce_limits", "impedance.nullspace_damping",
    "impedance.nullspace_stiffness", "impedance.stiffness", "limits.brake_fraction", "limits.external_torque",
    "limits.position", "limits.position_margin", "limits.torque", "limits.torque_margin", "limits.velocity",
    "limits.velocity_external_torque", "limits.velocity_margin", "mode", "normal_alignment.active",
    "normal_alignment.follow_reference", "normal_alignment.kd", "normal_alignment.kp",
    "normal_alignment.weight", "posture.active", "posture.kd", "posture.kp", "posture.nullspace",
    "posture.q_ref", "posture.weight", "qp_eps", "qp_max_iter", "regularisation", "singularity.active",
    "singularity.kd", "singularity.threshold", "singularity.weight",
)


def test_every_controller_key_added_since_the_first_record_says_how_older_records_ran():
    """A key added to the controller block after ``resolved.json`` began must be in ``ADDED_KEYS``
    (with the value older records ran with), or every older evaluation stops resuming."""
    from dataclasses import asdict

    from scp_wbc.config import flatten
    from scp_wbc.control import ControllerConfig
    from scp_wbc.control.config import ADDED_KEYS

    today = {key.partition(".")[2] for key in flatten(asdict(ControllerConfig()), "controller")}
    assert set(_KEYS_AT_FIRST_RECORD) <= today
    assert today - set(_KEYS_AT_FIRST_RECORD) == set(ADDED_KEYS)


#: The keys of each method's config when its evaluations began to record it in ``resolved.json``
#: (scp and mdp with the record itself, acp with ``ACPConfig``; before it acp recorded null).
_METHOD_KEYS_AT_FIRST_RECORD = {
    "scp": ("approach_band", "approach_speed", "constrain_outside", "contain", "contain_margin", "force_ref",
            "free_distance", "lift_distance", "lift_force", "lift_time", "max_correction", "max_depth",
            "normal_source", "observe_registered", "orientation", "primitive.blend_time", "primitive.dmp.alpha_x",
            "primitive.dmp.alpha_z", "primitive.dmp.min_radius", "primitive.dmp.n_basis", "primitive.dmp.n_steps",
            "primitive.max_accel", "primitive.max_angular_speed", "primitive.max_path_accel",
            "primitive.max_speed", "primitive.min_length", "primitive.timing", "reregister",
            "reregister_min_points", "touch_force", "use_mapper"),
    "mdp": ("primitive.blend_time", "primitive.dmp.alpha_x", "primitive.dmp.alpha_z", "primitive.dmp.min_radius",
            "primitive.dmp.n_basis", "primitive.dmp.n_steps", "primitive.max_accel", "primitive.max_angular_speed",
            "primitive.max_path_accel", "primitive.max_speed", "primitive.min_length", "primitive.timing"),
    "acp": ("max_offset", "rotational_stiffness", "tangential_stiffness"),
}


def test_every_method_key_added_since_the_first_record_says_how_older_records_ran():
    """A key added to a method's config after its first ``resolved.json`` must be in
    ``METHOD_ADDED_KEYS`` (with the value older records ran with), or its older evaluations stop
    resuming; every method with a config has an entry."""
    from scp_wbc.config import flatten
    from scp_wbc.eval.episode import METHOD_ADDED_KEYS
    from scp_wbc.eval.loop_eval import method_defaults
    from scp_wbc.methods import METHODS

    with_config = {m for m in METHODS if method_defaults(m) is not None}
    assert with_config == set(_METHOD_KEYS_AT_FIRST_RECORD) == set(METHOD_ADDED_KEYS)
    for method, first in _METHOD_KEYS_AT_FIRST_RECORD.items():
        today = {key.partition(".")[2] for key in flatten(method_defaults(method), "method")}
        assert set(first) <= today, method
        assert today - set(first) == set(METHOD_ADDED_KEYS[method]), method


def test_a_record_from_before_a_method_key_reads_as_it_ran(tmp_path, monkeypatch):
    """A method key listed as added reads, in a record that lacks it, as the value it names: the
    record resumes when that is today's value and restores it on a re-run when it is not."""
    from scp_wbc.eval import episode
    from scp_wbc.eval.loop_eval import recorded_options, resolved_changes

    task = "windscreen"
    now, rec, path = _record_without(tmp_path, task, "mdp", "method.primitive.blend_time")
    assert resolved_changes(path, now, "mdp") == ["method"]  # not listed: a lacking key is a change
    today = now["method"]["primitive"]["blend_time"]
    monkeypatch.setitem(episode.METHOD_ADDED_KEYS, "mdp", {"primitive.blend_time": today})
    assert resolved_changes(path, now, "mdp") == []
    assert recorded_options(path, task, "mdp", [], []).method_options == []
    monkeypatch.setitem(episode.METHOD_ADDED_KEYS, "mdp", {"primitive.blend_time": 2.0 * today + 0.1})
    assert resolved_changes(path, now, "mdp") == ["method"]
    back = recorded_options(path, task, "mdp", [], [])
    assert back.method_options == [f"primitive.blend_time={json.dumps(2.0 * today + 0.1)}"]
    assert back.unrestored == []
    assert json.loads(path.read_text()) == rec  # reading fills the parsed record, not the file
