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
    "scp_wbc.numerics",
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
    parser.add_argument("--numerics", choices=("native", "portable"), default=None,
                        help="CPU code paths of numpy, OpenBLAS, ProxSuite and torch: each library's own "
                             "choice for this CPU (native, the default) or their AVX2 paths (portable), so "
                             "that runs on CPUs that differ above AVX2 repeat bit for bit (scp_wbc.numerics; "
                             "also SCP_WBC_NUMERICS=portable)")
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


def _subcommand_index(argv: list[str]) -> int | None:
    """Index of the subcommand in ``argv`` (the first word that is not a top-level option or its value)."""
    k = 0
    while k < len(argv):
        if argv[k] == "--numerics":
            k += 2
        elif argv[k].startswith("-"):
            k += 1
        else:
            return k
    return None


def _requested_numerics(argv: list[str]) -> str | None:
    """The value of a top-level ``--numerics`` (before the subcommand), read before any library loads."""
    end = _subcommand_index(argv)
    for k, a in enumerate(argv[:end]):
        if a == "--numerics" and k + 1 < len(argv):
            return argv[k + 1]
        if a.startswith("--numerics="):
            return a.split("=", 1)[1]
    return None


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    numerics_mode = _requested_numerics(argv)
    if numerics_mode in ("native", "portable"):  # other values: argparse reports them below
        from scp_wbc import numerics

        try:
            numerics.request(numerics_mode)
        except numerics.NumericsError as exc:
            print(f"scp-wbc: error: {exc}", file=sys.stderr)
            return 2
    parser = build_parser()
    # `bench NAME ...`: everything after NAME belongs to the benchmark's own parser
    bench_args = None
    first = _subcommand_index(argv)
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
