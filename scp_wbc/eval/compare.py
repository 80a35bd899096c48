"""Two evaluations of the same trials, trial by trial (``scp-wbc compare A B``).

Two evaluation directories made with the same task (or task files that differ only in how the
task is executed: its controller and SCP settings), robot, seed and time budget hold the same
trials: trial K of group G has the same stain layout and episode seed in both. What differs is
what was changed between them (the method, its options, the checkpoint, the controller code).
At a fixed latency a trial the change did not touch repeats exactly, so the comparison tells the
trials it changed from those it left alone, and counts the successes it gained and lost; the
exact two-sided sign test (McNemar's) on those says whether the difference could be chance.
Given more than two directories, :func:`success_overlap` tells how the successes of all of them
fall on the trials they share: how many trials none, one, ... all of them cleaned, and which
trials each one alone cleaned.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

#: Record fields that measure the machine, not the trial: ignored when testing "identical".
TIMING_FIELDS = ("rtf", "policy_ms", "wall_time")
#: Trial-record fields on how a trial ran, not what it gave (the CPU code paths: scp_wbc.numerics).
PROVENANCE_FIELDS = ("numerics",)
#: spec.json keys that must agree for two directories to hold the same trials.
SAME_TRIALS_KEYS = ("task", "robot", "seed", "time_budget")


class CompareError(ValueError):
    """The two directories cannot be compared (missing files, other trials)."""


@dataclass
class Comparison:
    """Trial-by-trial comparison of evaluation B against A on the trials both hold.

    ``gained`` / ``lost``: (group, trial) that B cleaned and A did not / the reverse;
    ``p_value``: exact two-sided sign test of gained against lost (1.0 when both are 0);
    ``differences``: spec.json keys other than the trial-defining ones whose values differ, and
    ``numerics`` when the trials ran on other CPU code paths (:mod:`scp_wbc.numerics`).
    """

    common: int
    only_a: int
    only_b: int
    identical: int
    success_a: int
    success_b: int
    gained: list[tuple[int, int]] = field(default_factory=list)
    lost: list[tuple[int, int]] = field(default_factory=list)
    unsafe_a: int = 0
    unsafe_b: int = 0
    cells_left_a: int = 0
    cells_left_b: int = 0
    differences: dict[str, tuple[Any, Any]] = field(default_factory=dict)

    @property
    def changed(self) -> int:
        return self.common - self.identical

    @property
    def p_value(self) -> float:
        return sign_test(len(self.gained), len(self.lost))

    def to_dict(self) -> dict[str, Any]:
        return {"common": self.common, "only_a": self.only_a, "only_b": self.only_b,
                "identical": self.identical, "changed": self.changed, "success_a": self.success_a,
                "success_b": self.success_b, "gained": [list(t) for t in self.gained],
                "lost": [list(t) for t in self.lost], "p_value": self.p_value, "unsafe_a": self.unsafe_a,
                "unsafe_b": self.unsafe_b, "cells_left_a": self.cells_left_a, "cells_left_b": self.cells_left_b,
                "differences": {k: list(v) for k, v in self.differences.items()}}


def sign_test(gained: int, lost: int) -> float:
    """Exact two-sided binomial sign test p-value of ``gained`` against ``lost`` (p = 1/2)."""
    n = gained + lost
    if n == 0:
        return 1.0
    k = min(gained, lost)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0 ** n
    return min(1.0, 2.0 * tail)


def load_trials(directory: str | Path) -> dict[tuple[int, int], dict[str, Any]]:
    """``{(group, trial): record}`` from ``DIR/trials.jsonl`` (see
    :func:`~scp_wbc.eval.loop_eval.read_trials`)."""
    from scp_wbc.eval.loop_eval import read_trials

    path = Path(directory) / "trials.jsonl"
    if not path.is_file():
        raise CompareError(f"{directory}: no trials.jsonl (not an evaluation directory)")
    return read_trials(path)


def _spec(directory: str | Path) -> dict[str, Any]:
    from scp_wbc.eval.loop_eval import load_spec

    try:
        return asdict(load_spec(directory))
    except json.JSONDecodeError as exc:
        raise CompareError(f"{directory}/spec.json: not valid JSON ({exc})") from None


#: Task file sections that do not define the trials: two task files that differ only in these
#: (e.g. a controller setting) hold the same trials.
TASK_EXECUTION_SECTIONS = ("controller", "scp", "description")


def same_trials_task(task_a: str, task_b: str) -> bool:
    """Whether two task names or YAML paths (as given to ``eval``, read from the current
    directory) describe the same trials: equal, or both readable and equal in every section but
    :data:`TASK_EXECUTION_SECTIONS` (same name, surface, tool, contact, stains, start, episode
    and cameras)."""
    if task_a == task_b:
        return True
    from scp_wbc.config import ConfigError, to_dict
    from scp_wbc.sim.task import load_task

    try:
        da, db = to_dict(load_task(task_a)), to_dict(load_task(task_b))
    except (ConfigError, OSError):
        return False
    return all(da[k] == db[k] for k in da if k not in TASK_EXECUTION_SECTIONS)


def _identical(a: dict[str, Any], b: dict[str, Any]) -> bool:
    keys = (set(a) | set(b)) - set(TIMING_FIELDS) - set(PROVENANCE_FIELDS)
    return all(a.get(k) == b.get(k) for k in keys)


def _numerics_label(rec: dict[str, Any]) -> str:
    """The CPU code paths a trial ran on, in one line (records written before they were kept:
    ``not recorded``)."""
    n = rec.get("numerics")
    if not isinstance(n, dict):
        return "not recorded"
    return (f"{n.get('mode')}: OpenBLAS {n.get('openblas_core')}, torch {n.get('torch_cpu_capability')}, "
            f"oneDNN {'on' if n.get('torch_onednn') else 'off'}, {n.get('proxsuite_build')}, "
            f"numpy AVX-512 {'on' if n.get('numpy_avx512f') else 'off'}")


def _same_trials_specs(a: str | Path, b: str | Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """The two directories' ``spec.json``; :class:`CompareError` unless they hold the same trials."""
    spec_a, spec_b = _spec(a), _spec(b)
    other = [k for k in SAME_TRIALS_KEYS if spec_a.get(k) != spec_b.get(k)
             and not (k == "task" and same_trials_task(spec_a["task"], spec_b["task"]))]
    if other:
        raise CompareError(f"{a} and {b} do not hold the same trials: they differ in "
                           + ", ".join(f"{k} ({spec_a.get(k)!r} vs {spec_b.get(k)!r})" for k in other))
    return spec_a, spec_b


def check_same_trials(a: str | Path, b: str | Path) -> None:
    """Raise :class:`CompareError` unless evaluation directories ``a`` and ``b`` hold the same trials
    (same task, robot, seed and time budget; see :func:`compare_evaluations`)."""
    _same_trials_specs(a, b)


def compare_evaluations(a: str | Path, b: str | Path) -> Comparison:
    """Compare evaluation directory ``b`` against ``a`` on the trials both hold.

    Raises FileNotFoundError when either has no ``spec.json``, :class:`CompareError` when either
    has no ``trials.jsonl`` or they were made with another task, robot, seed or time budget (then
    trial K of group G is not the same trial). Two task files that differ only in how the task is
    executed (:func:`same_trials_task`) hold the same trials; ``differences`` then lists ``task``.
    """
    spec_a, spec_b = _same_trials_specs(a, b)
    differences = {k: (spec_a.get(k), spec_b.get(k)) for k in sorted(set(spec_a) | set(spec_b))
                   if (k not in SAME_TRIALS_KEYS + ("groups", "trials", "workers") or k == "task")
                   and spec_a.get(k) != spec_b.get(k)}
    ta, tb = load_trials(a), load_trials(b)
    keys = sorted(set(ta) & set(tb))
    modes_a, modes_b = (sorted({_numerics_label(t[k]) for k in keys}) for t in (ta, tb))
    if modes_a != modes_b:  # trials run on other CPU code paths need not repeat bit for bit
        differences["numerics"] = (modes_a, modes_b)
    c = Comparison(common=len(keys), only_a=len(set(ta) - set(tb)), only_b=len(set(tb) - set(ta)),
                   identical=0, success_a=0, success_b=0, differences=differences)
    for key in keys:
        ra, rb = ta[key], tb[key]
        c.identical += _identical(ra, rb)
        sa, sb = bool(ra.get("success")), bool(rb.get("success"))
        c.success_a += sa
        c.success_b += sb
        if sb and not sa:
            c.gained.append(key)
        elif sa and not sb:
            c.lost.append(key)
        c.unsafe_a += int(ra.get("unsafe_events") or 0)
        c.unsafe_b += int(rb.get("unsafe_events") or 0)
        c.cells_left_a += int(ra.get("cells_left") or 0)
        c.cells_left_b += int(rb.get("cells_left") or 0)
    return c


def format_comparison(c: Comparison, a: str, b: str) -> str:
    """A few lines of text: what differs, how many trials changed, the successes gained and lost."""
    lines = [f"A = {a}", f"B = {b}"]
    for k, (va, vb) in c.differences.items():
        lines.append(f"  {k}: {va!r} -> {vb!r}")
    if c.common == 0:
        lines.append("no trial in common")
        return "\n".join(lines)
    lines.append(f"{c.common} trials in both ({c.only_a} only in A, {c.only_b} only in B): "
                 f"{c.identical} identical, {c.changed} changed")
    lines.append(f"success  A {c.success_a}/{c.common} ({c.success_a / c.common:.2f})   "
                 f"B {c.success_b}/{c.common} ({c.success_b / c.common:.2f})")
    lines.append(f"B gained {len(c.gained)}, lost {len(c.lost)} (sign test p = {c.p_value:.3f})")
    if c.gained:
        lines.append("  gained: " + " ".join(f"{g}/{k}" for g, k in c.gained))
    if c.lost:
        lines.append("  lost:   " + " ".join(f"{g}/{k}" for g, k in c.lost))
    lines.append(f"cells left in all: A {c.cells_left_a}, B {c.cells_left_b}; "
                 f"unsafe events: A {c.unsafe_a}, B {c.unsafe_b}")
    return "\n".join(lines)


@dataclass
class Overlap:
    """Successes of several evaluations on the trials all of them hold.

    ``by_count[k]``: trials cleaned by exactly ``k`` of the evaluations (``k = 0 .. n``);
    ``success[i]`` / ``alone[i]``: trials evaluation ``i`` cleaned / cleaned and no other did;
    ``per_group[i]``: evaluation ``i``'s successes per group (groups sorted).
    """

    common: int
    groups: list[int]
    by_count: list[int]
    success: list[int]
    alone: list[list[tuple[int, int]]]
    per_group: list[list[int]]

    def to_dict(self) -> dict[str, Any]:
        return {"common": self.common, "groups": self.groups, "by_count": self.by_count,
                "success": self.success, "alone": [[list(t) for t in a] for a in self.alone],
                "per_group": self.per_group}


def success_overlap(dirs: list[str | Path]) -> Overlap:
    """How the successes of the evaluations ``dirs`` (at least two) fall on their common trials.

    Every directory must hold the same trials as the first one (as in
    :func:`compare_evaluations`; raises :class:`CompareError` otherwise).
    """
    if len(dirs) < 2:
        raise CompareError("an overlap needs at least two evaluation directories")
    for d in dirs[1:]:
        _same_trials_specs(dirs[0], d)
    trials = [load_trials(d) for d in dirs]
    keys = sorted(set.intersection(*(set(t) for t in trials)))
    ok = [[bool(t[k].get("success")) for k in keys] for t in trials]
    n = len(dirs)
    count = [sum(col) for col in zip(*ok)] if keys else []
    groups = sorted({g for g, _ in keys})
    return Overlap(
        common=len(keys), groups=groups,
        by_count=[sum(1 for c in count if c == j) for j in range(n + 1)],
        success=[sum(o) for o in ok],
        alone=[[k for k, s, c in zip(keys, o, count) if s and c == 1] for o in ok],
        per_group=[[sum(s for k, s in zip(keys, o) if k[0] == g) for g in groups] for o in ok])


def format_overlap(o: Overlap, dirs: list[str]) -> str:
    """A few lines of text: trials cleaned by 0 .. n of the evaluations, each one's successes."""
    lines = [f"{o.common} trials in all {len(dirs)}; cleaned by 0 .. {len(dirs)} of them: "
             + " / ".join(str(c) for c in o.by_count)]
    w = max(len(d) for d in dirs)
    for d, s, a, pg in zip(dirs, o.success, o.alone, o.per_group):
        lines.append(f"  {d:<{w}}  {s:>4} cleaned, {len(a):>3} by it alone; per group "
                     + " / ".join(str(x) for x in pg))
    return "\n".join(lines)
