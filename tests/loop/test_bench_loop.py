"""``scp-wbc bench loop``: the policy settings it times under, and its refusals."""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

from scp_wbc.bench import loop
from scp_wbc.config import ConfigError


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    loop.add_arguments(p)
    return p.parse_args(list(argv))


def test_action_horizon_sets_how_often_the_policy_runs():
    """T_a = 2 asks for an inference every 0.2 s of simulated time: at least 4 in 1 s, where the
    default T_a = 8 asks for at most 2; every figure of the method records what it ran with."""
    figs = loop.run(_args("--methods", "dp", "--duration", "1.0", "--action-horizon", "2", "--inference-steps", "4"))
    by_name = {f["figure"]: f for f in figs}
    assert by_name["stage_dp_policy"]["calls"] >= 4
    assert all(f["action_horizon"] == 2 and f["inference_steps"] == 4 for f in figs)
    assert by_name["rtf_dp"]["value"] > 0


def test_policy_settings_refused_without_a_learned_method_or_out_of_range():
    with pytest.raises(ConfigError, match="runs a policy"):
        loop.run(_args("--methods", "expert", "--action-horizon", "4"))
    with pytest.raises(ConfigError, match="pred_horizon 16"):
        loop.run(_args("--methods", "dp", "--action-horizon", "17"))
