"""``scp-wbc bench NAME [--json]``."""

from __future__ import annotations

import argparse
import importlib

BENCHES = ("sim", "controller", "ik", "mapping", "dmp", "demos", "policy", "loop")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark and print its figures",
                       description="Benchmarks print a table, or JSON lines with --json.")
    bsub = p.add_subparsers(dest="bench", metavar="NAME", required=True)
    for name in BENCHES:
        try:
            mod = importlib.import_module(f"scp_wbc.bench.{name}")
        except ModuleNotFoundError as exc:
            if exc.name and f"scp_wbc.bench.{name}".startswith(exc.name):
                continue
            raise
        bp = bsub.add_parser(name, help=(mod.__doc__ or name).strip().splitlines()[0])
        bp.add_argument("--json", action="store_true", help="one JSON object per figure")
        if hasattr(mod, "add_arguments"):
            mod.add_arguments(bp)
        bp.set_defaults(func=_make_runner(mod))


def _make_runner(mod):
    def _run(args: argparse.Namespace) -> int:
        from scp_wbc.bench import print_figures

        print_figures(mod.run(args), args.json)
        return 0

    return _run
