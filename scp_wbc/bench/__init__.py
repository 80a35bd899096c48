"""Benchmarks behind ``scp-wbc bench NAME``: each module ``scp_wbc.bench.<name>`` exposes
``add_arguments(parser)`` (optional) and ``run(args) -> list[dict]`` returning figures
``{"bench", "figure", "value", "unit", ...}``."""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable, Iterable
from typing import Any


def figure(bench: str, name: str, value: float, unit: str, **extra: Any) -> dict[str, Any]:
    """One benchmark figure in the JSON-lines layout."""
    return {"bench": bench, "figure": name, "value": float(value), "unit": unit, **extra}


def time_calls(fn: Callable[[], Any], repeats: int, warmup: int = 3) -> list[float]:
    """Wall time of ``repeats`` calls of ``fn`` in seconds (after ``warmup`` calls)."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def time_calls_cpu(fn: Callable[[], Any], repeats: int, warmup: int = 3) -> tuple[list[float], list[float]]:
    """Wall and process-CPU seconds of ``repeats`` calls of ``fn`` (CPU time is robust to other
    processes sharing the cores)."""
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return wall, cpu


def median(xs: Iterable[float]) -> float:
    return float(statistics.median(list(xs)))


def percentile(xs: Iterable[float], q: float) -> float:
    xs = sorted(xs)
    if not xs:
        return float("nan")
    k = min(len(xs) - 1, max(0, int(round(q / 100.0 * (len(xs) - 1)))))
    return float(xs[k])


def print_figures(figures: list[dict[str, Any]], as_json: bool) -> None:
    """Print figures as a table, or one JSON object per line."""
    if as_json:
        for f in figures:
            print(json.dumps(f))
        return
    extras = sorted({k for f in figures for k in f} - {"bench", "figure", "value", "unit"})
    header = ["bench", "figure", "value", "unit", *extras]
    rows = [[str(f.get(k, "")) if k != "value" else f"{f['value']:.4g}" for k in header] for f in figures]
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths)))
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)))
