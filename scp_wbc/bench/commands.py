"""``scp-wbc bench NAME [--json] [options]``.

A benchmark module is imported only when it runs, so the CLI starts fast; its own options
(``add_arguments``) are parsed then, and ``scp-wbc bench NAME --help`` lists them.
"""

from __future__ import annotations

import argparse
import importlib

#: name -> one-line description (the module docstring's first line says the same).
BENCHES = {
    "sim": "MuJoCo plant: step time with the tool in contact, time per camera frame",
    "controller": "whole-body controller tick, beside mink's IK iteration and placo's DynamicsSolver",
    "ik": "pose IK: placo against mink on the same targets",
    "mapping": "similarity mapping of one 16-point intent segment",
    "dmp": "pose DMP fit + rollout, beside movement_primitives",
    "demos": "demonstrations per minute and dataset size per episode",
    "policy": "diffusion policy inference latency, training steps/s, parameter counts",
    "loop": "closed-loop real-time factor per method and time per stage",
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark and print its figures",
                       description="Benchmarks print a table, or JSON lines with --json.")
    bsub = p.add_subparsers(dest="bench", metavar="NAME", required=True)
    for name, text in BENCHES.items():
        bp = bsub.add_parser(name, help=text, description=text, add_help=False)
        bp.set_defaults(func=_run, bench_args=[])


def _run(args: argparse.Namespace) -> int:
    from scp_wbc.bench import print_figures

    mod = importlib.import_module(f"scp_wbc.bench.{args.bench}")
    parser = argparse.ArgumentParser(prog=f"scp-wbc bench {args.bench}", description=BENCHES[args.bench])
    parser.add_argument("--json", action="store_true", help="one JSON object per figure")
    if hasattr(mod, "add_arguments"):
        mod.add_arguments(parser)
    try:
        opts = parser.parse_args(args.bench_args)
    except SystemExit as exc:  # --help (0) or a bad option (2): argparse has printed the message
        return int(exc.code or 0)
    opts.debug = getattr(args, "debug", False)
    print_figures(mod.run(opts), opts.json)
    return 0
