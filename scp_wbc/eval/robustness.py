"""The robustness matrix (``scp-wbc robustness``): each method's trials in each world.

An evaluation directory (``spec.json`` and ``trials.jsonl`` of ``scp-wbc eval``) has a *world*,
its spec's ``disturbances`` (the surface moved or tilted, torque-sensor noise, a push on the
tool; none: the world of the demonstrations), and a *variant*, its method with whatever else
changes how the method runs (method options, controller options, the contact frame). For each
task, the matrix has one row per world and one column per variant, and every cell counts the
same trials: those that every evaluation of the task holds (trial K of group G is the same
stain layout and episode seed in all of them, :mod:`scp_wbc.eval.compare`). A cell gives the
trials cleaned, those with an unsafe event and the stained cells left over them all; a
disturbed cell also gives, against the same variant as demonstrated, the trials the
disturbance cost and gave (exact sign test, :func:`~scp_wbc.eval.compare.sign_test`).
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from scp_wbc.eval.compare import CompareError, check_same_trials, load_trials, sign_test
from scp_wbc.eval.report import LABELS, METHOD_ORDER, TASK_ORDER, checkpoint_option, policy_options

log = logging.getLogger(__name__)

#: The world of the demonstrations.
AS_DEMONSTRATED = "as demonstrated"


def world_label(disturbances: dict[str, Any]) -> str:
    """A short name of a spec's ``disturbances`` (SI units as stored: m, deg, N m, N)."""
    parts = []
    d = dict(disturbances or {})
    if d.get("surface_offset"):
        parts.append(f"moved {1e3 * float(d['surface_offset']):g} mm")
    if d.get("surface_shift") and any(float(v) for v in d["surface_shift"]):
        parts.append("shifted (" + ", ".join(f"{1e3 * float(v):g}" for v in d["surface_shift"]) + ") mm")
    if d.get("surface_tilt_deg"):
        parts.append(f"tilted {float(d['surface_tilt_deg']):g} deg")
    if d.get("torque_noise_std"):
        parts.append(f"torque noise {float(d['torque_noise_std']):g} N m")
    if d.get("push_force") and any(float(v) for v in d["push_force"]):
        parts.append("push (" + ", ".join(f"{float(v):g}" for v in d["push_force"]) + ") N")
    known = {"surface_offset", "surface_shift", "surface_tilt_deg", "torque_noise_std", "push_force",
             "push_delay", "push_duration"}
    parts += [f"{k}={d[k]}" for k in sorted(set(d) - known)]
    return " + ".join(parts) if parts else AS_DEMONSTRATED


def variant_label(spec: dict[str, Any]) -> str:
    """The method of a spec with what else changes how it runs, e.g. ``SCP reregister=false``
    (method and controller options, a contact frame other than the tool's, DDIM steps other than
    the checkpoint's, an action horizon other than the runner's, a checkpoint other than the task's default:
    :func:`~scp_wbc.eval.report.checkpoint_option`)."""
    method = str(spec.get("method", "?"))
    extra = list(spec.get("method_options") or []) + list(spec.get("controller_options") or [])
    if spec.get("contact_frame", "tool") != "tool":
        extra.append(f"contact_frame={spec['contact_frame']}")
    extra += policy_options(spec)
    ckpt = checkpoint_option(spec.get("checkpoint"), str(spec.get("task")), str(spec.get("robot")))
    if ckpt:
        extra.append(ckpt)
    return " ".join([LABELS.get(method, method), *extra])


@dataclass
class Evaluation:
    """One evaluation directory: its task, variant, world and ``{(group, trial): record}``."""

    path: Path
    task: str
    method: str
    variant: str
    world: str
    trials: dict[tuple[int, int], dict[str, Any]]


def read_spec(directory: str | Path) -> dict[str, Any]:
    """``spec.json`` of an evaluation directory as ``eval`` would resume it
    (:func:`~scp_wbc.eval.loop_eval.load_spec`); :class:`~scp_wbc.eval.compare.CompareError`
    when it is missing or unreadable."""
    from scp_wbc.eval.loop_eval import load_spec

    d = Path(directory)
    try:
        return asdict(load_spec(d))
    except json.JSONDecodeError as exc:
        raise CompareError(f"{d / 'spec.json'}: not valid JSON ({exc})") from None
    except (FileNotFoundError, TypeError, ValueError) as exc:
        raise CompareError(f"{d}: not an evaluation directory of scp-wbc eval ({exc})") from None


def load_evaluation(directory: str | Path) -> Evaluation:
    """Read ``spec.json`` and ``trials.jsonl`` of an evaluation directory.

    Raises :class:`~scp_wbc.eval.compare.CompareError` when either is missing or unreadable."""
    d = Path(directory)
    spec = read_spec(d)
    trials = load_trials(d)
    if not trials:
        raise CompareError(f"{d}/trials.jsonl: no finished trial")
    task = Path(str(spec["task"])).stem if str(spec["task"]).endswith((".yaml", ".yml")) else str(spec["task"])
    return Evaluation(d, task, str(spec["method"]), variant_label(spec), world_label(spec.get("disturbances") or {}),
                      trials)


def has_finished_trial(directory: Path) -> bool:
    """Whether ``directory/trials.jsonl`` holds at least one finished trial."""
    from scp_wbc.eval.loop_eval import read_trials

    return bool(read_trials(Path(directory) / "trials.jsonl"))


def find_evaluations(dirs: list[str | Path]) -> list[Evaluation]:
    """Every evaluation (a directory holding ``spec.json``) at or below ``dirs``; one that has
    not finished a trial yet (no ``trials.jsonl``, or an empty one: still starting) is left out
    with a warning, any other unreadable one is an error."""
    found: list[Evaluation] = []
    for root in dirs:
        root = Path(root)
        if not root.exists():
            raise FileNotFoundError(f"{root}: no such directory")
        specs = [root / "spec.json"] if (root / "spec.json").is_file() else sorted(root.rglob("spec.json"))
        for s in specs:
            if not has_finished_trial(s.parent):
                read_spec(s.parent)  # a broken spec is an error all the same
                log.warning("%s: no finished trial yet, left out", s.parent)
                continue
            found.append(load_evaluation(s.parent))
    if not found:
        raise FileNotFoundError(f"no evaluation (spec.json) below {', '.join(str(d) for d in dirs)}")
    return found


@dataclass
class Cell:
    """One variant in one world over the task's common trials.

    ``gained`` / ``lost``: trials this world cleaned and the variant's as-demonstrated one did
    not / the reverse (None for that row itself or when the variant was not run undisturbed)."""

    path: str
    cleaned: int
    trials: int
    unsafe: int
    cells_left: int
    gained: int | None = None
    lost: int | None = None

    @property
    def p_value(self) -> float | None:
        return None if self.gained is None or self.lost is None else sign_test(self.gained, self.lost)

    def to_dict(self) -> dict[str, Any]:
        return {"path": self.path, "cleaned": self.cleaned, "trials": self.trials, "unsafe": self.unsafe,
                "cells_left": self.cells_left, "gained": self.gained, "lost": self.lost, "p_value": self.p_value}

    def markdown(self) -> str:
        s = f"{self.cleaned}"
        if self.unsafe:
            s += f", {self.unsafe} unsafe"
        s += f" [{self.cells_left}]"
        if self.gained is not None and self.lost is not None:
            s += f" (+{self.gained} / -{self.lost}, p = {self.p_value:.2f})"
        return s


@dataclass
class TaskMatrix:
    """The worlds (rows) x variants (columns) of one task, on ``keys`` (the common trials)."""

    task: str
    keys: list[tuple[int, int]]
    worlds: list[str]
    variants: list[str]
    cells: dict[tuple[str, str], Cell] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"task": self.task, "trials": [list(k) for k in self.keys], "worlds": self.worlds,
                "variants": self.variants,
                "cells": [{"world": w, "variant": v, **c.to_dict()} for (w, v), c in self.cells.items()]}

    def markdown(self) -> str:
        lines = [f"### {self.task} ({len(self.keys)} trials)", "",
                 "| world | " + " | ".join(self.variants) + " |", "|---|" + "---|" * len(self.variants)]
        for w in self.worlds:
            row = [self.cells[(w, v)].markdown() if (w, v) in self.cells else "--" for v in self.variants]
            lines.append(f"| {w} | " + " | ".join(row) + " |")
        return "\n".join(lines) + "\n"


def _cell(ev: Evaluation, keys: list[tuple[int, int]], base: Evaluation | None) -> Cell:
    recs = [ev.trials[k] for k in keys]
    ok = [bool(r.get("success")) for r in recs]
    cell = Cell(str(ev.path), sum(ok), len(keys), sum(1 for r in recs if int(r.get("unsafe_events") or 0) > 0),
                sum(int(r.get("cells_left") or 0) for r in recs))
    if base is not None and base is not ev:
        ref = [bool(base.trials[k].get("success")) for k in keys]
        cell.gained = sum(1 for a, b in zip(ref, ok) if b and not a)
        cell.lost = sum(1 for a, b in zip(ref, ok) if a and not b)
    return cell


def _variant_key(variant: str, evs: list[Evaluation]) -> tuple[int, str]:
    method = next(e.method for e in evs if e.variant == variant)
    return (METHOD_ORDER.index(method) if method in METHOD_ORDER else len(METHOD_ORDER), variant)


def robustness_matrices(evaluations: list[Evaluation]) -> list[TaskMatrix]:
    """One :class:`TaskMatrix` per task, its cells on the trials every evaluation of it holds.

    Raises :class:`~scp_wbc.eval.compare.CompareError` when two evaluations of a task do not hold
    the same trials (another robot, seed or time budget), when two share task, variant and world
    (which one is the cell would be a guess) or when a task's evaluations hold no trial in common."""
    by_task: dict[str, list[Evaluation]] = {}
    for ev in evaluations:
        by_task.setdefault(ev.task, []).append(ev)
    out = []
    for task in sorted(by_task, key=lambda t: (TASK_ORDER.index(t) if t in TASK_ORDER else len(TASK_ORDER), t)):
        evs = by_task[task]
        for ev in evs[1:]:
            check_same_trials(evs[0].path, ev.path)
        seen: dict[tuple[str, str], Evaluation] = {}
        for ev in evs:
            key = (ev.world, ev.variant)
            if key in seen:
                raise CompareError(f"{task}, {ev.variant}, {ev.world}: two evaluations ({seen[key].path} and "
                                   f"{ev.path}); give one of them")
            seen[key] = ev
        keys = sorted(set.intersection(*(set(ev.trials) for ev in evs)))
        if not keys:
            raise CompareError(f"{task}: the evaluations hold no trial in common "
                               f"({', '.join(str(ev.path) for ev in evs)})")
        worlds = sorted({ev.world for ev in evs}, key=lambda w: (w != AS_DEMONSTRATED, w))
        variants = sorted({ev.variant for ev in evs}, key=lambda v: _variant_key(v, evs))
        m = TaskMatrix(task, keys, worlds, variants)
        for (w, v), ev in seen.items():
            m.cells[(w, v)] = _cell(ev, keys, seen.get((AS_DEMONSTRATED, v)))
        out.append(m)
    return out


def robustness_markdown(matrices: list[TaskMatrix]) -> str:
    """The matrices as markdown, with a line on how to read a cell."""
    head = ("Trials cleaned of the task's common trials (those with an unsafe event) [stained cells left over "
            "them]; in a disturbed row, against the same column as demonstrated: (+trials gained / -trials lost, "
            "exact two-sided sign test).\n")
    return "\n".join([head, *(m.markdown() for m in matrices)])
