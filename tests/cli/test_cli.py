"""The top-level CLI: help, benchmark option passing, JSON lines, one-line errors with exit 2."""

from __future__ import annotations

import json

import pytest

from scp_wbc.cli import main


def test_help_lists_every_subcommand(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    for cmd in ("robots", "tasks", "demos", "train", "eval", "run", "demo", "report", "compare", "robustness", "prior",
                "bench"):
        assert cmd in out


def test_bench_json_lines_with_options_passed_through(capsys):
    assert main(["bench", "mapping", "--json", "--repeats", "3", "--seed", "1"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.startswith("{")]
    figs = {f["figure"]: f for f in lines}
    assert "map_segment_median" in figs
    assert figs["map_segment_median"]["bench"] == "mapping" and figs["map_segment_median"]["unit"] == "us"
    assert figs["map_segment_median"]["value"] > 0


def test_bench_policy_times_the_asked_inference_steps(capsys):
    assert main(["bench", "policy", "--json", "--configs", "cpu", "--repeats", "2", "--train-repeats", "1",
                 "--threads", "1", "--inference-steps", "3"]) == 0
    figs = {f["figure"]: f for f in map(json.loads, capsys.readouterr().out.splitlines()) if f.get("bench") == "policy"}
    assert figs["infer_median"]["ddim_steps"] == 3 and figs["infer_median"]["value"] > 0


def test_bench_table_and_help(capsys):
    assert main(["bench", "dmp", "--help"]) == 0
    assert "--repeats" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [["bench", "mapping", "--bogus"], ["bench", "nosuch"], ["robots", "--bogus"],
                                  ["run", "--method", "nosuch"], ["train", "--data", "d", "--out", "o", "--threads", "0"]])
def test_bad_arguments_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        code = main(argv)
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "error:" in err.strip().splitlines()[-1]  # the reason is one line (after argparse usage, if any)
