"""The controller benchmark produces the documented figures (values are not asserted)."""

import argparse
import math

from scp_wbc.bench import controller as bench


def test_bench_figures():
    args = argparse.Namespace(robot="iiwa14", ticks=30, backend="proxsuite", json=True)
    figs = {f["figure"]: f for f in bench.run(args)}
    for name in ("tick_median", "tick_p99", "mink_iter_median", "placo_tick_median", "ratio_vs_mink",
                 "ratio_vs_placo", "stage_model_median", "stage_tasks_median", "stage_limits_median",
                 "stage_qp_median", "stage_estimator_median"):
        assert name in figs, name
        assert math.isfinite(figs[name]["value"]) and figs[name]["value"] > 0
        assert figs[name]["bench"] == "controller"
    assert figs["tick_median"]["unit"] == "us"
    assert abs(figs["ratio_vs_mink"]["value"] - figs["tick_median"]["value"] / figs["mink_iter_median"]["value"]) < 1e-9
