"""Revisions of the primitive defaults: what an evaluation recorded under an earlier one runs with."""

import json

import pytest

from scp_wbc.config import ConfigError
from scp_wbc.eval.episode import load_setup, method_config, method_kwargs
from scp_wbc.eval.loop_eval import EvalSpec, evaluate, load_spec, resolved_method
from scp_wbc.methods.mdp import MDPConfig, MDPMethod
from scp_wbc.methods.primitive import PRIMITIVE_DEFAULTS, PrimitiveConfig, primitive_defaults_options
from scp_wbc.methods.registry import make_method

_SPEC = {"task": "whiteboard", "robot": "iiwa14", "groups": 1, "trials": 1, "seed": 0,
         "checkpoint": None, "demos": None, "ee_frame": None, "time_budget": 0.2, "latency": "measured",
         "workers": 1, "keep_logs_per_group": 0, "save_all_logs": False, "disturbances": {},
         "method_options": [], "contact_frame": "tool", "controller_options": [], "controller_defaults": 2}


def test_each_revision_names_the_options_that_restore_it():
    assert PRIMITIVE_DEFAULTS == 3 and EvalSpec("t", "r", "m").primitive_defaults == PRIMITIVE_DEFAULTS
    assert PrimitiveConfig().max_accel is None
    for method in ("scp", "mdp"):
        assert primitive_defaults_options(1, method) == ["primitive.max_accel=null"]
        assert primitive_defaults_options(2, method) == ["primitive.max_accel=3.0"]
        assert primitive_defaults_options(3, method) == []
    for method in ("dp", "acp", "expert"):  # no primitive: nothing to restore
        assert primitive_defaults_options(2, method) == []
    with pytest.raises(ValueError, match="revision 9"):
        primitive_defaults_options(9, "scp")


@pytest.mark.parametrize("method", ["scp", "mdp"])
@pytest.mark.parametrize("revision, limit", [(None, None), (2, 3.0), (3, None)])
def test_a_spec_runs_with_the_bend_limit_of_its_revision(tmp_path, method, revision, limit):
    spec = dict(_SPEC, method=method)
    if revision is not None:  # None: written before the key
        spec["primitive_defaults"] = revision
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    old = load_spec(tmp_path)
    assert old.primitive_defaults == (revision or 1)
    assert resolved_method("whiteboard", method, old.effective_method_options())["primitive"]["max_accel"] == limit
    assert resolved_method("whiteboard", method, [])["primitive"]["max_accel"] is None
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
    assert rec["config"]["primitive_defaults"] == 3
    assert rec["config"]["method_options"] == ["primitive.max_accel=3"]
    assert len((tmp_path / "trials.jsonl").read_text().splitlines()) == 1
    now = load_spec(tmp_path)
    assert (now.primitive_defaults, now.effective_method_options()) == (3, ["primitive.max_accel=3"])
    with pytest.raises(ValueError, match="primitive defaults of revision 3"):
        evaluate(EvalSpec(**base), tmp_path, progress=False)
    # a spec from before the key ran without the limit, as today's default does: the same method
    old = tmp_path / "old"
    old.mkdir()
    (old / "spec.json").write_text(json.dumps(dict(_SPEC, method="mdp")))
    assert evaluate(EvalSpec(**base), old, progress=False)["config"]["primitive_defaults"] == 3
