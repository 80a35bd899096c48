"""Two evaluations of the same trials, trial by trial (``scp-wbc compare A B``).

Two evaluation directories made with the same task (or task files that differ only in how the
task is executed: its controller, SCP and ACP settings), robot, seed and time budget hold the same
trials: trial K of group G has the same stain layout and episode seed in both. What differs is
what was changed between them (the method, its options, the checkpoint, the controller code).
At a fixed latency a trial the change did not touch repeats exactly, so the comparison tells the
trials it changed from those it left alone, and counts the successes it gained and lost; the
exact two-sided sign test (McNemar's) on those says whether the difference could be chance.
Given more than two directories, :func:`success_overlap` tells how the successes of all of them
fall on the trials they share: how many trials none, one, ... all of them cleaned, and which
trials each one alone cleaned. Evaluations run with other time budgets are compared at a budget
``S`` no longer than either (``budget``; ``--budget S``): every trial as it stood at ``S`` s
(:func:`outcome_at`), which is what a run with budget ``S`` gives when the first ``S`` s of a
trial repeat (a fixed latency).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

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
    ``budget``: the time budget (s) both were taken at, None for their own (the same);
    ``cells_left_a`` / ``_b`` are None when some trial's cells left at ``budget`` are not known
    (it ran on past it and has no saved run log).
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
    cells_left_a: int | None = 0
    cells_left_b: int | None = 0
    differences: dict[str, tuple[Any, Any]] = field(default_factory=dict)
    budget: float | None = None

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
                "differences": {k: list(v) for k, v in self.differences.items()}, "budget": self.budget}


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
TASK_EXECUTION_SECTIONS = ("controller", "scp", "acp", "description")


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


def resolved_differences(a: str | Path, b: str | Path, method_a: str | None,
                         method_b: str | None) -> dict[str, tuple[Any, Any]]:
    """The controller and method settings (dotted keys, e.g. ``controller.force.kp`` or
    ``method.tangential_stiffness``) in which the two directories' ``resolved.json`` differ: what
    the task file and defaults gave each, which their specs alone do not show when a task file
    was edited between them. Empty where either has no record; the method's settings only for
    the same method (a record's ``"method": null`` is that method's defaults)."""
    from scp_wbc.config import flatten
    from scp_wbc.eval.loop_eval import RESOLVED_FILE, read_resolved

    recs = []
    for d, method in ((a, method_a), (b, method_b)):
        try:
            rec = read_resolved(Path(d) / RESOLVED_FILE, method)
        except ValueError as exc:
            raise CompareError(str(exc)) from None
        if rec is None:
            return {}
        recs.append(rec)
    sections = ["controller"] + (["method"] if method_a == method_b else [])
    out: dict[str, tuple[Any, Any]] = {}
    for sec in sections:
        fa, fb = flatten(recs[0].get(sec), sec), flatten(recs[1].get(sec), sec)
        out.update({k: (fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)})
    return out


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


def time_budget(spec: dict[str, Any]) -> float:
    """The time budget (s) an evaluation's trials ran under: its spec's, else its task's."""
    if spec.get("time_budget") is not None:
        return float(spec["time_budget"])
    from scp_wbc.sim.task import load_task

    return float(load_task(spec["task"]).episode.time_budget)


def _trial_keys(budget: float | None) -> tuple[str, ...]:
    """The spec keys that must agree for the same trials: at a common ``budget`` the time budgets may differ."""
    return SAME_TRIALS_KEYS if budget is None else tuple(k for k in SAME_TRIALS_KEYS if k != "time_budget")


def _same_trials_specs(a: str | Path, b: str | Path,
                       budget: float | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """The two directories' ``spec.json``; :class:`CompareError` unless they hold the same trials
    (with ``budget``: whatever their time budgets, if it is no longer than either)."""
    spec_a, spec_b = _spec(a), _spec(b)
    other = [k for k in _trial_keys(budget) if spec_a.get(k) != spec_b.get(k)
             and not (k == "task" and same_trials_task(spec_a["task"], spec_b["task"]))
             and not (k == "time_budget" and time_budget(spec_a) == time_budget(spec_b))]
    if other:
        hint = (" (compare them at a budget both ran, --budget S)"
                if other == ["time_budget"] else "")
        raise CompareError(f"{a} and {b} do not hold the same trials: they differ in "
                           + ", ".join(f"{k} ({spec_a.get(k)!r} vs {spec_b.get(k)!r})" for k in other) + hint)
    if budget is not None:
        if not (isinstance(budget, (int, float)) and budget > 0):
            raise CompareError(f"budget: expected seconds > 0, got {budget!r}")
        short = [f"{d} ran {time_budget(sp):g} s" for d, sp in ((a, spec_a), (b, spec_b)) if time_budget(sp) < budget]
        if short:
            raise CompareError(f"budget {budget:g} s is longer than a run: {', '.join(short)}")
    return spec_a, spec_b


def check_same_trials(a: str | Path, b: str | Path) -> None:
    """Raise :class:`CompareError` unless evaluation directories ``a`` and ``b`` hold the same trials
    (same task, robot, seed and time budget; see :func:`compare_evaluations`)."""
    _same_trials_specs(a, b)


@dataclass(frozen=True)
class Outcome:
    """A trial as it stood at a time budget: cleaned, when it ended (s), its unsafe events and the
    cells left (None: not known)."""

    success: bool
    end: float
    unsafe: int
    cells_left: int | None


def outcome_at(record: dict[str, Any], budget: float | None, log: str | Path | None = None) -> Outcome:
    """Trial ``record`` (a ``trials.jsonl`` line) as it stood ``budget`` s into it (None: at its end).

    A trial that ended by then (clean, or stopped by an unsafe event) is its record; one that ran on
    past it is not clean there and had no unsafe event (an evaluation ends a trial at its first:
    ``LoopConfig.stop_on_unsafe``, which ``scp-wbc eval`` does not turn off), and its cells
    left are read from its run log ``log`` (``stains_remaining`` at the last sample up to
    ``budget``), None without one."""
    end = float(record.get("sim_time") or 0.0)
    cells = record.get("cells_left")
    full = Outcome(bool(record.get("success")), end, int(record.get("unsafe_events") or 0),
                   None if cells is None else int(cells))
    if budget is None or end <= budget + 1e-9:
        return full
    left = None
    if log is not None and Path(log).is_file():
        from scp_wbc.eval.log import RunLog, RunLogError

        try:
            run = RunLog.load(log)
        except RunLogError:
            run = None
        if run is not None and len(run.time):
            i = int(np.searchsorted(run.time, budget + 1e-9, side="right")) - 1
            left = int(run.stains_remaining[max(i, 0)])
    return Outcome(False, float(budget), 0, left)


def _log_path(directory: str | Path, key: tuple[int, int]) -> Path:
    return Path(directory) / "logs" / f"g{key[0]}_t{key[1]}.npz"


def compare_evaluations(a: str | Path, b: str | Path, budget: float | None = None) -> Comparison:
    """Compare evaluation directory ``b`` against ``a`` on the trials both hold.

    Raises FileNotFoundError when either has no ``spec.json``, :class:`CompareError` when either
    has no ``trials.jsonl`` or they were made with another task, robot, seed or time budget (then
    trial K of group G is not the same trial). Two task files that differ only in how the task is
    executed (:func:`same_trials_task`) hold the same trials; ``differences`` then lists ``task``.
    With ``budget`` (s, no longer than either run's) the time budgets may differ and every trial
    is taken as it stood at ``budget`` (:func:`outcome_at`); "identical" then means the same
    outcome there.
    """
    spec_a, spec_b = _same_trials_specs(a, b, budget)
    differences = {k: (spec_a.get(k), spec_b.get(k)) for k in sorted(set(spec_a) | set(spec_b))
                   if (k not in _trial_keys(budget) + ("groups", "trials", "workers") or k == "task")
                   and spec_a.get(k) != spec_b.get(k)}
    differences.update(resolved_differences(a, b, spec_a.get("method"), spec_b.get("method")))
    ta, tb = load_trials(a), load_trials(b)
    keys = sorted(set(ta) & set(tb))
    modes_a, modes_b = (sorted({_numerics_label(t[k]) for k in keys}) for t in (ta, tb))
    if modes_a != modes_b:  # trials run on other CPU code paths need not repeat bit for bit
        differences["numerics"] = (modes_a, modes_b)
    c = Comparison(common=len(keys), only_a=len(set(ta) - set(tb)), only_b=len(set(tb) - set(ta)),
                   identical=0, success_a=0, success_b=0, differences=differences,
                   budget=None if budget is None else float(budget))
    for key in keys:
        ra, rb = ta[key], tb[key]
        if budget is None:
            c.identical += _identical(ra, rb)
            oa, ob = outcome_at(ra, None), outcome_at(rb, None)
        else:
            oa, ob = outcome_at(ra, budget, _log_path(a, key)), outcome_at(rb, budget, _log_path(b, key))
            c.identical += (oa.success, round(oa.end, 6), oa.cells_left) == (ob.success, round(ob.end, 6),
                                                                               ob.cells_left)
        c.success_a += oa.success
        c.success_b += ob.success
        if ob.success and not oa.success:
            c.gained.append(key)
        elif oa.success and not ob.success:
            c.lost.append(key)
        c.unsafe_a += oa.unsafe
        c.unsafe_b += ob.unsafe
        c.cells_left_a = None if c.cells_left_a is None or oa.cells_left is None else c.cells_left_a + oa.cells_left
        c.cells_left_b = None if c.cells_left_b is None or ob.cells_left is None else c.cells_left_b + ob.cells_left
    return c


def format_comparison(c: Comparison, a: str, b: str) -> str:
    """A few lines of text: what differs, how many trials changed, the successes gained and lost."""
    lines = [f"A = {a}", f"B = {b}"]
    for k, (va, vb) in c.differences.items():
        lines.append(f"  {k}: {va!r} -> {vb!r}")
    if c.budget is not None:
        lines.append(f"every trial as it stood {c.budget:g} s into it")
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

    def cells(n: int | None) -> str:
        return "n/a" if n is None else str(n)

    unknown = (" (n/a: a trial ran past the budget and has no saved run log)"
               if c.cells_left_a is None or c.cells_left_b is None else "")
    lines.append(f"cells left in all: A {cells(c.cells_left_a)}, B {cells(c.cells_left_b)}{unknown}; "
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


def success_overlap(dirs: list[str | Path], budget: float | None = None) -> Overlap:
    """How the successes of the evaluations ``dirs`` (at least two) fall on their common trials.

    Every directory must hold the same trials as the first one (as in
    :func:`compare_evaluations`; raises :class:`CompareError` otherwise); with ``budget`` a trial
    counts as cleaned when it was clean by then (:func:`outcome_at`).
    """
    if len(dirs) < 2:
        raise CompareError("an overlap needs at least two evaluation directories")
    for d in dirs[1:]:
        _same_trials_specs(dirs[0], d, budget)
    trials = [load_trials(d) for d in dirs]
    keys = sorted(set.intersection(*(set(t) for t in trials)))
    ok = [[outcome_at(t[k], budget).success for k in keys] for t in trials]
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
