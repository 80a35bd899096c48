"""``scp-wbc`` command line: one entry point, one subcommand per job.

Subcommands are contributed by ``scp_wbc.<area>.commands`` modules, each exposing
``register(subparsers)``; handlers receive the parsed ``argparse.Namespace`` and return an
exit code. Expected errors (bad config, missing file, ...) print one line and exit 2 unless
``--debug`` is given.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from scp_wbc import __version__

#: Modules that contribute subcommands, in help order.
COMMAND_MODULES = (
    "scp_wbc.robot.commands",
    "scp_wbc.expert.commands",
    "scp_wbc.policy.commands",
    "scp_wbc.eval.commands",
    "scp_wbc.eval.loop_commands",
    "scp_wbc.bench.commands",
)


class CliError(Exception):
    """An error to report in one line with exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="scp-wbc",
        description="Whole-body control with a Surface Constraint Policy for wiping tasks.",
    )
    parser.add_argument("--version", action="version", version=f"scp-wbc {__version__}")
    parser.add_argument("--debug", action="store_true", help="show full tracebacks")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and name.startswith(exc.name):
                continue
            raise
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    # `bench NAME ...`: everything after NAME belongs to the benchmark's own parser
    bench_args = None
    first = next((k for k, a in enumerate(argv) if not a.startswith("-")), None)
    if first is not None and argv[first] == "bench" and len(argv) > first + 1 and not argv[first + 1].startswith("-"):
        bench_args, argv = argv[first + 2:], argv[:first + 2]
    args = parser.parse_args(argv)
    if bench_args is not None:
        args.bench_args = bench_args
    logging.basicConfig(level=logging.DEBUG if args.debug else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (CliError, ValueError, FileNotFoundError, KeyError, RuntimeError) as exc:
        if args.debug:
            raise
        print(f"scp-wbc {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
