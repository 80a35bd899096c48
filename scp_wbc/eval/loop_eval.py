"""Evaluation of any method under the closed-loop runner: groups x trials, parallel, resumable.

Same trial organisation as :mod:`scp_wbc.eval.trials` (group ``g`` draws its stain layout
from ``group_seed(S, g)``, trial ``k`` runs with ``trial_seed(S, g, k)``) and the same
``results.json`` record, so every method's numbers are comparable. Each finished trial is
appended to ``DIR/trials.jsonl`` at once; a rerun with the same arguments skips the trials
already there (resume). ``workers`` > 1 runs trials in that many processes. The run logs of
the first ``keep_logs_per_group`` trials of every group are saved as ``DIR/logs/g{g}_t{k}.npz``
(the report's curves use 2 per group, as the paper).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np


def _controller_defaults() -> int:
    """Today's revision of the controller defaults (:data:`~scp_wbc.control.config.CONTROLLER_DEFAULTS`)."""
    from scp_wbc.control.config import CONTROLLER_DEFAULTS

    return CONTROLLER_DEFAULTS


def _primitive_defaults() -> int:
    """Today's revision of the primitive defaults (:data:`~scp_wbc.methods.primitive.PRIMITIVE_DEFAULTS`)."""
    from scp_wbc.methods.primitive import PRIMITIVE_DEFAULTS

    return PRIMITIVE_DEFAULTS


@dataclass
class EvalSpec:
    """What to evaluate (names or YAML paths) and how."""

    task: str
    robot: str
    method: str
    groups: int = 5
    trials: int = 20
    seed: int = 0
    checkpoint: str | None = None
    demos: str | None = None
    ee_frame: str | None = None
    time_budget: float | None = None
    latency: str | float = "measured"
    workers: int = 1
    keep_logs_per_group: int = 2
    save_all_logs: bool = False
    disturbances: dict[str, Any] = field(default_factory=dict)
    method_options: list[str] = field(default_factory=list)  # KEY=VALUE of the method's config
    contact_frame: str = "tool"  # LoopConfig.contact_frame; "reference" in specs written before the key
    controller_options: list[str] = field(default_factory=list)  # KEY=VALUE of the controller block
    controller_defaults: int = field(default_factory=_controller_defaults)  # revision it ran under
    primitive_defaults: int = field(default_factory=_primitive_defaults)  # revision of PrimitiveConfig's
    inference_steps: int | None = None  # DDIM steps per inference; None: the checkpoint's
    action_horizon: int | None = None  # policy steps executed per inference (T_a); None: the runner's 8

    def effective_method_options(self) -> list[str]:
        """The method options that give today's code this spec's method: those that restore the
        primitive defaults of its revision
        (:func:`~scp_wbc.methods.primitive.primitive_defaults_options`), then its own."""
        from scp_wbc.methods.primitive import primitive_defaults_options

        return primitive_defaults_options(self.primitive_defaults, self.method) + list(self.method_options)

    def effective_controller_options(self) -> list[str]:
        """The controller options that give today's code this spec's controller: those that restore
        the defaults of its revision (:func:`~scp_wbc.control.config.defaults_options`), then its own."""
        from scp_wbc.control.config import defaults_options

        return defaults_options(self.controller_defaults) + list(self.controller_options)

    def loop_config(self) -> Any:
        """The runner's settings (:class:`~scp_wbc.eval.runner.LoopConfig`) every trial of this spec
        runs with."""
        from scp_wbc.eval.runner import LoopConfig

        return LoopConfig(time_budget=self.time_budget, latency=self.latency, contact_frame=self.contact_frame,
                          controller_options=self.effective_controller_options(),
                          action_horizon=self.action_horizon or LoopConfig.action_horizon)


#: what a spec.json written before a key ran with (how it replays and resumes)
LEGACY_SPEC = {"method_options": [], "contact_frame": "reference",
               "controller_options": ["normal_alignment.follow_reference=false"], "controller_defaults": 1,
               "primitive_defaults": 1}


def resolved_controller(task: str, controller_options: list[str]) -> dict[str, Any]:
    """The controller block (as a dict) that ``task`` (name or path) runs with under these options."""
    from scp_wbc.config import apply_overrides
    from scp_wbc.expert.episode import controller_config_for
    from scp_wbc.sim.task import load_task

    cfg = apply_overrides(controller_config_for(load_task(task)), list(controller_options), "--controller-option")
    return asdict(cfg)


def resolved_method(task: str, method: str, method_options: list[str]) -> dict[str, Any] | None:
    """The method's config (as a dict; None for a method without one) that ``task`` runs with under
    these options."""
    from scp_wbc.config import to_dict
    from scp_wbc.eval.episode import method_config
    from scp_wbc.sim.task import load_task

    cfg = method_config(method, list(method_options), load_task(task))
    return None if cfg is None else to_dict(cfg)


_WORKER: dict[str, Any] = {}


def spec_setup(spec: EvalSpec) -> Any:
    """The task, robot, policy and prior (:class:`~scp_wbc.eval.episode.TrialSetup`) the trials of
    ``spec`` share."""
    from scp_wbc.eval.episode import load_setup

    return load_setup(spec.task, spec.robot, spec.method, checkpoint=spec.checkpoint, demos=spec.demos,
                      ee_frame=spec.ee_frame, method_options=spec.effective_method_options(),
                      inference_steps=spec.inference_steps, action_horizon=spec.action_horizon)


def _setup(spec: EvalSpec) -> Any:
    import torch

    torch.set_num_threads(1)
    return spec_setup(spec)


def _init_worker(spec_dict: dict[str, Any], parent_pid: int | None = None) -> None:
    """Load what the trials of one evaluation share into this process's ``_WORKER`` (a pool
    worker's, or the main process's for ``workers`` = 1: whatever an earlier evaluation in the
    same process left there, its layouts included, is dropped). A pool worker is given its
    parent's pid and ends when the parent does (:func:`~scp_wbc.eval.parent_watch.exit_with_parent`)."""
    if parent_pid is not None:
        from scp_wbc.eval.parent_watch import exit_with_parent

        exit_with_parent(parent_pid)
    os.environ.setdefault("MUJOCO_GL", "egl")
    _WORKER.clear()
    spec = EvalSpec(**spec_dict)
    _WORKER["spec"] = spec
    _WORKER["setup"] = _setup(spec)
    from scp_wbc import numerics

    _WORKER["numerics"] = numerics.report()  # the code paths this process's trials ran on


class TrialNotFoundError(LookupError):
    """The asked (group, trial) is outside an evaluation directory's spec."""


@dataclass
class TrialReplay:
    """What re-runs one trial of an evaluation: its spec, stain layout, episode seed and, when the
    trial has run, its ``trials.jsonl`` record."""

    spec: EvalSpec
    group: int
    trial: int
    layout: list[Any]
    seed: int
    record: dict[str, Any] | None
    #: With ``restore``: the options appended to the spec's to give back what ``resolved.json``
    #: records (None without ``restore`` or without a record).
    restored: RecordedOptions | None = None

    @property
    def unrestored(self) -> list[str]:
        """The recorded settings (dotted keys) left at today's value."""
        return self.restored.unrestored if self.restored is not None else []

    def overriding(self, controller_options: list[str]) -> TrialReplay:
        """This replay with ``controller_options`` (``KEY=VALUE`` of the controller block) placed
        after every option of its spec, the restored ones included: an explicit change for the
        replay wins over what the evaluation recorded."""
        return replace(self, spec=replace(self.spec, controller_options=[*self.spec.controller_options,
                                                                        *controller_options]))

    def controller(self) -> dict[str, Any]:
        """The controller block (a dict) the replay's spec resolves to, its options applied: what
        ``resolved.json`` records for a trial run so (the method's own changes, such as DP's force
        task off, come on top of it when the trial runs)."""
        return resolved_controller(self.spec.task, self.spec.effective_controller_options())


def load_spec(out: str | Path) -> EvalSpec:
    """The :class:`EvalSpec` stored in ``out/spec.json`` (unknown keys are an error)."""
    path = Path(out) / "spec.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no evaluation spec (is {out} an evaluation directory?)")
    data = json.loads(path.read_text())
    for key, value in LEGACY_SPEC.items():  # written before the key existed: run as it ran
        data.setdefault(key, value)
    known = set(EvalSpec.__dataclass_fields__)
    bad = sorted(set(data) - known)
    if bad:
        raise ValueError(f"{path}: unknown keys {bad}; expected some of {sorted(known)}")
    return EvalSpec(**data)


def trial_replay(out: str | Path, group: int, trial: int, restore: bool = False) -> TrialReplay:
    """Layout, seed and record of trial ``trial`` of group ``group`` of the evaluation in ``out``.

    The layout is :func:`~scp_wbc.eval.trials.group_layout`, as :func:`evaluate` draws it, and
    the episode seed is ``trial_seed(seed, group, trial)``; with a fixed ``latency`` (seconds) the
    re-run repeats the trial, with ``"measured"`` it repeats it only up to timing. ``restore``: the
    spec's options end with those that give back the configuration ``out/resolved.json`` records
    (:func:`recorded_options`) where the task file changed since.

    Raises:
        ValueError: with ``restore``, a ``resolved.json`` that is not valid JSON.
    """
    from scp_wbc.eval.trials import group_layout, trial_seed
    from scp_wbc.sim.task import load_task

    spec = load_spec(out)
    if not (0 <= group < spec.groups and 0 <= trial < spec.trials):
        raise TrialNotFoundError(f"{out}: group {group} trial {trial} is outside its {spec.groups} groups x "
                                 f"{spec.trials} trials")
    layout = group_layout(load_task(spec.task), spec.seed, group)
    rec = _done_trials(Path(out) / "trials.jsonl", spec).get((group, trial))
    back = (recorded_options(Path(out) / RESOLVED_FILE, spec.task, spec.method, spec.effective_controller_options(),
                             spec.effective_method_options()) if restore else None)
    if back is not None:
        spec = replace(spec, controller_options=list(spec.controller_options) + back.controller_options,
                       method_options=list(spec.method_options) + back.method_options)
    return TrialReplay(spec=spec, group=group, trial=trial, layout=layout,
                       seed=trial_seed(spec.seed, group, trial), record=rec, restored=back)


def _run_one(args: tuple[int, int, str]) -> dict[str, Any]:
    from scp_wbc.eval.episode import run_trial
    from scp_wbc.eval.metrics import trial_metrics
    from scp_wbc.eval.runner import Disturbances
    from scp_wbc.eval.trials import trial_seed

    g, k, out = args
    spec: EvalSpec = _WORKER["spec"]
    setup = _WORKER["setup"]
    if "layouts" not in _WORKER:
        from scp_wbc.eval.trials import group_layout

        _WORKER["layouts"] = [group_layout(setup.task, spec.seed, i) for i in range(spec.groups)]
    layout = _WORKER["layouts"][g]
    loop = spec.loop_config()
    dist = Disturbances(**spec.disturbances)
    log, res = run_trial(setup, seed=trial_seed(spec.seed, g, k), layout=layout, loop=loop, disturbances=dist,
                         extra_meta={"group": g, "trial": k})
    if spec.save_all_logs or k < spec.keep_logs_per_group:
        log.save(Path(out) / "logs" / f"g{g}_t{k}.npz")
    m = trial_metrics(log)
    return {"group": g, "trial": k, **m.to_json(), "rtf": res.rtf, "sim_time": res.sim_time,
            "ended": res.ended, "policy_ms": res.timing.get("policy", {}).get("mean_ms"),
            "numerics": _WORKER["numerics"]}


def read_trials(path: Path) -> dict[tuple[int, int], dict[str, Any]]:
    """``{(group, trial): record}`` from a ``trials.jsonl`` (none if the file is missing); a line cut
    by a crash or without its group and trial is skipped, a trial recorded twice keeps its last."""
    done: dict[tuple[int, int], dict[str, Any]] = {}
    if not path.is_file():
        return done
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
            done[(int(rec["group"]), int(rec["trial"]))] = rec
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            continue
    return done


#: the controller and method configurations an evaluation's trials ran with, task file included
RESOLVED_FILE = "resolved.json"


def method_defaults(method: str) -> dict[str, Any] | None:
    """The config (as a dict) ``method`` gets with no option and no task section; None for a method
    without one. A record written before a method had a config (``"method": null``) ran with these."""
    from scp_wbc.config import to_dict
    from scp_wbc.eval.episode import method_config

    cfg = method_config(method, [], None)
    return None if cfg is None else json.loads(json.dumps(to_dict(cfg), default=float))


def read_resolved(path: Path, method: str | None) -> dict[str, Any] | None:
    """The record of ``path`` (a ``resolved.json``), None where there is none; a recorded
    ``method: null`` reads as :func:`method_defaults` of ``method`` (it took no config then), and
    a controller or method key added since the record was written reads as the value it ran with
    before the key existed (:data:`scp_wbc.control.config.ADDED_KEYS`,
    :data:`scp_wbc.eval.episode.METHOD_ADDED_KEYS`).

    Raises:
        ValueError: the record is not valid JSON.
    """
    if not path.is_file():
        return None
    try:
        rec = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc}); it records what this evaluation ran with") from None
    if rec.get("method", 0) is None and method is not None:
        rec = {**rec, "method": method_defaults(method)}
    from scp_wbc.control.config import ADDED_KEYS
    from scp_wbc.eval.episode import METHOD_ADDED_KEYS

    _add_missing_keys(rec.get("controller"), ADDED_KEYS)
    _add_missing_keys(rec.get("method"), METHOD_ADDED_KEYS.get(method or "", {}))
    return rec


def _add_missing_keys(section: Any, added: dict[str, object]) -> None:
    """Set each dotted key of ``added`` that ``section`` (a recorded controller or method block,
    parsed from its file) lacks to the value it ran with before the key existed, in place."""
    for dotted, value in added.items():
        *parents, leaf = dotted.split(".")
        node = section
        for name in parents:
            node = node.get(name) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.setdefault(leaf, value)


def resolved_changes(path: Path, resolved: dict[str, Any], method: str) -> list[str] | None:
    """The sections (``controller``, ``method``) of ``resolved`` that differ from the record in
    ``path`` (:func:`read_resolved`); None where there is no record.

    Raises:
        ValueError: the record is not valid JSON.
    """
    before = read_resolved(path, method)
    if before is None:
        return None
    now = json.loads(json.dumps(resolved, default=float))  # as it reads back from disk
    return [k for k in now if before.get(k) != now[k]]


@dataclass(frozen=True)
class RecordedOptions:
    """The options that give back, under today's task file and defaults, the configuration an
    evaluation recorded in its ``resolved.json``: ``key=value`` items (values as JSON) to go after
    the spec's own controller and method options."""

    controller_options: list[str]
    method_options: list[str]
    #: Dotted keys (``controller.KEY``, ``method.KEY``) left at today's value: a setting the record
    #: or today's config lacks, or a recorded value today's config refuses.
    unrestored: list[str]

    @property
    def sections(self) -> list[str]:
        """The sections (``controller``, ``method``) in which today's configuration differed from
        the record: those with a restored or an unrestored setting."""
        unrestored = {key.partition(".")[0] for key in self.unrestored}
        return [sec for sec, opts in (("controller", self.controller_options), ("method", self.method_options))
                if opts or sec in unrestored]


def recorded_options(path: Path, task: str, method: str, controller_options: list[str],
                     method_options: list[str]) -> RecordedOptions | None:
    """What turns the configuration ``task`` and these options give today back into the record in
    ``path`` (:func:`read_resolved`), setting by setting; None where there is no record.

    Raises:
        ValueError: the record is not valid JSON.
    """
    from scp_wbc.config import ConfigError, flatten

    rec = read_resolved(path, method)
    if rec is None:
        return None

    def resolve(section: str, options: list[str]) -> dict[str, Any]:
        cfg = (resolved_controller(task, options) if section == "controller"
               else resolved_method(task, method, options))
        return flatten(json.loads(json.dumps(cfg, default=float)), section)

    base = {"controller": list(controller_options), "method": list(method_options)}
    restore: dict[str, list[str]] = {"controller": [], "method": []}
    unrestored: list[str] = []
    missing = object()
    for section in ("controller", "method"):
        old, new = flatten(rec.get(section), section), resolve(section, base[section])
        for key in sorted(set(old) | set(new)):
            if old.get(key, missing) == new.get(key, missing):
                continue
            if key not in old or key not in new:
                unrestored.append(key)
                continue
            option = f"{key[len(section) + 1:]}={json.dumps(old[key])}"
            try:
                again = resolve(section, base[section] + restore[section] + [option])
            except ConfigError:
                unrestored.append(key)
                continue
            if again.get(key, missing) != old[key]:
                unrestored.append(key)
                continue
            restore[section].append(option)
    return RecordedOptions(restore["controller"], restore["method"], unrestored)


def _check_resolved(path: Path, resolved: dict[str, Any], method: str) -> None:
    """Record ``resolved`` (the controller and method configs) in ``path``, or check it against the
    record an earlier run of the same evaluation left there. The spec names a task file; this record
    holds what its ``controller:``, ``scp:`` and ``acp:`` sections gave, so a task file edited between
    two runs of one evaluation is an error rather than two configurations mixed in one
    ``trials.jsonl``. A directory from before the record gets it now."""
    now = json.loads(json.dumps(resolved, default=float))  # as it reads back from disk
    changed = resolved_changes(path, resolved, method)
    if changed is not None:
        if changed:
            raise ValueError(f"{path.parent} ran with another {' and '.join(changed)} configuration than "
                             f"the task file and defaults give now (recorded in {path.name}; the task file "
                             "or a default changed since); use another --out")
        return
    path.write_text(json.dumps(now, indent=1))


def _done_trials(path: Path, spec: EvalSpec) -> dict[tuple[int, int], dict[str, Any]]:
    return {key: rec for key, rec in read_trials(path).items() if key[0] < spec.groups and key[1] < spec.trials}


def evaluate(spec: EvalSpec, out: str | Path, *, progress: bool = True,
             on_trial: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run (or resume) the evaluation; writes ``out/results.json`` and returns its record.

    DDIM steps or an action horizon equal to the default are recorded as the default (None)."""
    from scp_wbc.eval.commands import results_record
    from scp_wbc.eval.metrics import TrialMetrics, aggregate

    from scp_wbc.eval.episode import check_policy_settings, resolve_checkpoint
    from scp_wbc.methods.registry import LEARNED, METHODS

    if spec.method not in METHODS:
        raise ValueError(f"unknown method {spec.method!r}; known: {', '.join(METHODS)}")
    checkpoint = None
    if spec.method in LEARNED:
        checkpoint = resolve_checkpoint(spec.task, spec.robot, spec.checkpoint)  # fail before creating anything
    steps, horizon = check_policy_settings(spec.method, checkpoint, spec.inference_steps, spec.action_horizon)
    spec = replace(spec, inference_steps=steps, action_horizon=horizon)  # the defaults by name are the defaults
    controller = resolved_controller(spec.task, spec.effective_controller_options())  # a bad key fails here
    method_cfg = resolved_method(spec.task, spec.method, spec.effective_method_options())
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "logs").mkdir(exist_ok=True)
    spec_path = out / "spec.json"
    spec_json = json.loads(json.dumps(asdict(spec), default=float))  # as it reads back from disk
    if spec_path.is_file():
        prev = load_spec(out)  # keys written before they existed take the values they ran with
        if prev.checkpoint == spec.checkpoint:  # a default asked by name in a spec written before it read as one
            old_steps, old_horizon = check_policy_settings(prev.method, checkpoint, prev.inference_steps,
                                                           prev.action_horizon)
            prev = replace(prev, inference_steps=old_steps, action_horizon=old_horizon)
        old = json.loads(json.dumps(asdict(prev), default=float))
        keys = ("task", "robot", "method", "seed", "checkpoint", "time_budget", "latency", "disturbances",
                "contact_frame", "inference_steps", "action_horizon")
        same = {k: old.get(k) for k in keys} == {k: spec_json.get(k) for k in keys}
        if same:  # the same controller and method, whichever options and defaults revisions spelled them
            same = (resolved_controller(spec.task, prev.effective_controller_options()) == controller
                    and resolved_method(spec.task, spec.method, prev.effective_method_options()) == method_cfg)
        if not same:
            raise ValueError(f"{out} holds another evaluation ({old.get('method')} on {old.get('task')}/"
                             f"{old.get('robot')}, seed {old.get('seed')}, time budget {old.get('time_budget')}, "
                             f"latency {old.get('latency')}, disturbances {old.get('disturbances')}, "
                             f"method options {old.get('method_options')} on the primitive defaults of "
                             f"revision {old.get('primitive_defaults')}, contact frame "
                             f"{old.get('contact_frame')}, controller options {old.get('controller_options')} on the "
                             f"controller defaults of revision {old.get('controller_defaults')}, inference steps "
                             f"{old.get('inference_steps') or 'of the checkpoint'}, action horizon "
                             f"{old.get('action_horizon') or 'of the runner'}); "
                             "use another --out")
    _check_resolved(out / RESOLVED_FILE, {"controller": controller, "method": method_cfg}, spec.method)
    spec_path.write_text(json.dumps(spec_json, indent=1))
    lines_path = out / "trials.jsonl"
    done = _done_trials(lines_path, spec)
    todo = [(g, k, str(out)) for g in range(spec.groups) for k in range(spec.trials) if (g, k) not in done]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=spec.groups * spec.trials, initial=len(done), unit="trial",
                   desc=f"eval {spec.method} {Path(spec.task).stem}/{Path(spec.robot).stem}")

    def record(rec: dict[str, Any]) -> None:
        done[(rec["group"], rec["trial"])] = rec
        with lines_path.open("a") as f:
            f.write(json.dumps(rec, default=float) + "\n")
        if bar is not None:
            bar.update(1)
        if on_trial is not None:
            on_trial(rec)

    try:
        if todo and spec.workers > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            ctx = mp.get_context("spawn")
            with ProcessPoolExecutor(spec.workers, mp_context=ctx, initializer=_init_worker,
                                     initargs=(spec_json, os.getpid())) as pool:
                futs = [pool.submit(_run_one, a) for a in todo]
                for f in as_completed(futs):
                    record(f.result())
        elif todo:
            _init_worker(spec_json)
            for a in todo:
                record(_run_one(a))
    finally:
        if bar is not None:
            bar.close()
    fields = set(TrialMetrics.__dataclass_fields__)
    groups = [[TrialMetrics(**{k: v for k, v in done[(g, k)].items() if k in fields})
               for k in range(spec.trials) if (g, k) in done] for g in range(spec.groups)]
    summary = aggregate(groups)
    rtf = [r.get("rtf") for r in done.values() if r.get("rtf")]
    config = {"groups": spec.groups, "trials_per_group": spec.trials, "checkpoint": spec.checkpoint,
              "time_budget": spec.time_budget, "latency": spec.latency, "disturbances": spec.disturbances,
              "method_options": list(spec.method_options), "contact_frame": spec.contact_frame,
              "controller_options": list(spec.controller_options),
              "controller_defaults": spec.controller_defaults, "primitive_defaults": spec.primitive_defaults,
              "inference_steps": spec.inference_steps, "action_horizon": spec.action_horizon,
              "runner": "closed_loop",
              "rtf_mean": float(np.mean(rtf)) if rtf else None}
    rec = results_record(spec.task, spec.robot, spec.method, summary, spec.seed, config)
    (out / "results.json").write_text(json.dumps([rec], indent=2, default=float))
    return rec
