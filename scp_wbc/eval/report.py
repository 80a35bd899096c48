"""Paper-style tables and figures from evaluation directories (``scp-wbc report``).

Tables (markdown, one per task, as the paper's Tables I-III): per method the success rate
``mean +- std`` over groups and the AWT over successful trials (``mean +- std`` over groups
when the per-trial lines are present), plus SAE, peak acceleration and unsafe events. Two rows
are read from the saved run logs (``DIR/logs``, every trial with ``eval --save-logs``): the mean
normal force in contact, and the position SAE measured from the pressed depth, ``|d + delta|``
with ``d`` the tool frame's signed distance from the surface and ``delta`` the compression of
the task's compliant tool at the task's reference force. The plain position SAE ``|d|`` counts
that compression as error, so a method that presses as demonstrated scores worse on it than one
that barely touches. The failure rows (cells removed, failure modes, cells left) come from the
record, or, for an evaluation written before the record carried them, from its run logs when
every trial has one. The aim row (:mod:`scp_wbc.eval.aim`) says how close the policy's
intents, and the tool in contact, came to the cells a failed trial left: more than the tool's
half-width means it never went there; the next row, how many of the cells left had been wiped
with some of the valid passes their stain needs (stubborn stains need two); the last, how many
failed trials left a residue that no camera of the policy showed inside its crop at the end
(:mod:`scp_wbc.eval.residue`; recorded by evaluations since it existed).

Figures (PNG, matplotlib Agg), as the paper's Figs. 7-8: for each task, the position and
orientation SAE during contact and the acceleration and curvature profiles of the tool path,
each the mean +- std band over 10 trajectories (the first two trials of each of five groups,
read from ``DIR/logs/g{g}_t{k}.npz``), on the time since the first contact.
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: column order of the tables and legend order of the figures
METHOD_ORDER = ("expert", "dp", "mdp", "acp", "scp")
LABELS = {"expert": "Expert", "dp": "DP", "mdp": "MDP", "acp": "ACP", "scp": "SCP"}
COLORS = {"expert": "#555555", "dp": "#d62728", "mdp": "#ff7f0e", "acp": "#2ca02c", "scp": "#1f77b4"}
TASK_ORDER = ("whiteboard", "freeform", "windscreen")


def find_results(dirs: list[Path]) -> list[tuple[Path, dict[str, Any]]]:
    """Every (directory, record) of the ``results.json`` files below ``dirs``."""
    out = []
    for d in dirs:
        d = Path(d)
        if not d.exists():
            raise FileNotFoundError(f"{d}: no such results directory")
        files = [d] if d.is_file() else sorted(d.rglob("results.json"))
        for f in files:
            try:
                recs = json.loads(f.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise ValueError(f"{f}: not a results.json ({exc})") from exc
            for r in recs if isinstance(recs, list) else [recs]:
                out.append((f.parent, r))
    if not out:
        raise FileNotFoundError(f"no results.json below {', '.join(str(d) for d in dirs)}")
    return out


def _group_stats(d: Path, key: str = "wipe_times") -> tuple[float | None, float | None]:
    """Mean and std over groups of the per-group mean of ``key`` over successful trials."""
    f = d / "trials.jsonl"
    if not f.is_file():
        return None, None
    per: dict[int, list[float]] = defaultdict(list)
    for line in f.read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if r.get("success") and r.get(key) is not None:
            per[int(r.get("group", 0))].append(float(r[key]))
    means = [float(np.mean(v)) for v in per.values() if v]
    if not means:
        return None, None
    return float(np.mean(means)), float(np.std(means))


def pressed_depth(task_name: str) -> float | None:
    """Compression (m) of the task's tool at its reference force, or None if the task cannot be loaded."""
    try:
        from scp_wbc.methods.scp import tool_depth
        from scp_wbc.sim.task import load_task

        task = load_task(task_name)
    except Exception:  # noqa: BLE001 - a record of a task file that is gone: leave the row empty
        return None
    return float(tool_depth(task.tool, float(task.contact.force_ref)))


def run_logs(d: Path) -> list[Any]:
    """The run logs in ``d/logs`` (``g*_t*.npz``, in name order); a damaged one is skipped (the
    table says how many trials there were)."""
    from scp_wbc.eval.log import RunLog

    out = []
    for f in sorted((d / "logs").glob("g*_t*.npz")) if (d / "logs").is_dir() else []:
        try:
            out.append(RunLog.load(f))
        except Exception:  # noqa: BLE001 - a damaged log is skipped
            continue
    return out


def contact_stats(d: Path, depth: float | None, logs: list[Any] | None = None
                  ) -> tuple[float | None, float | None]:
    """(mean normal force N, mean position SAE from the pressed depth mm) in contact over all
    run logs in ``d/logs`` (per-trial means, averaged); ``logs``: those logs, already loaded."""
    forces, errs = [], []
    for log in run_logs(d) if logs is None else logs:
        m = np.asarray(log.in_contact, bool)
        if not m.any():
            continue
        forces.append(float(np.mean(np.asarray(log.force_gt, float)[m])))
        if depth is not None:
            errs.append(1e3 * float(np.mean(np.abs(np.asarray(log.surface_distance, float)[m] + depth))))
    return (float(np.mean(forces)) if forces else None, float(np.mean(errs)) if errs else None)


def failure_stats(d: Path, r: dict[str, Any]) -> tuple[float | None, dict[str, int] | None, float | None]:
    """(mean share of cells removed, failed trials per failure mode, median cells left by the failed
    trials) of one evaluation; ``(None, None, None)`` where neither the record nor a complete set of
    run logs gives them."""
    if r.get("cleaned_fraction") is not None:
        return r["cleaned_fraction"], dict(r.get("failures") or {}), r.get("cells_left_median")
    from scp_wbc.eval.log import RunLog
    from scp_wbc.eval.metrics import failure_summary, trial_outcome

    files = sorted((d / "logs").glob("g*_t*.npz")) if (d / "logs").is_dir() else []
    if not files or len(files) < int(r.get("trials") or 0):
        return None, None, None
    try:
        outcomes = [trial_outcome(RunLog.load(f)) for f in files]
    except Exception:  # noqa: BLE001 - a damaged log: the rows stay empty rather than wrong
        return None, None, None
    s = failure_summary(outcomes)
    return s["cleaned_fraction"], s["failures"], s["cells_left_median"]


def residue_stats(d: Path) -> tuple[int, int, float | None]:
    """(failed trials whose residue no policy camera showed at the end, failed trials that record
    it, their median ``residue_px``) from ``d/trials.jsonl`` (:mod:`scp_wbc.eval.residue`)."""
    f = d / "trials.jsonl"
    px = []
    for line in f.read_text().splitlines() if f.is_file() else []:
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if not r.get("success") and r.get("residue_px") is not None:
            px.append(int(r["residue_px"]))
    return sum(p == 0 for p in px), len(px), (float(np.median(px)) if px else None)


@dataclass
class AimStats:
    """Where the failed trials of one evaluation left their stains (from the run logs that record it).

    Attributes:
        aim_mm: median over the failed trials of :func:`~scp_wbc.eval.aim.intent_gap`, mm.
        contact_mm: median of :func:`~scp_wbc.eval.aim.contact_gap`, mm (inf: never touched).
        part_wiped: share of the cells left that had some but not all of their passes.
        trials: how many failed trials' logs carry the data.
    """

    aim_mm: float | None = None
    contact_mm: float | None = None
    part_wiped: float | None = None
    trials: int = 0


def aim_stats(d: Path, task_name: str, logs: list[Any] | None = None) -> AimStats:
    """:class:`AimStats` of the run logs in ``d/logs`` (``logs``: those logs, already loaded)."""
    from scp_wbc.eval.aim import contact_gap, intent_gap

    logs = run_logs(d) if logs is None else logs
    if not logs:
        return AimStats()
    try:
        from scp_wbc.sim.surfaces import make_surface
        from scp_wbc.sim.task import load_task

        surface = make_surface(load_task(task_name).surface)
    except Exception:  # noqa: BLE001 - a record of a task file that is gone: leave the row empty
        return AimStats()
    gaps, touch, left, part = [], [], 0, 0
    for log in logs:
        g, c = intent_gap(log, surface), contact_gap(log, surface)
        if g is None:
            continue
        gaps.append(1e3 * g)
        touch.append(np.inf if c is None else 1e3 * c)
        if log.meta.get("cells_left_part_wiped") is not None:
            left += len(log.meta["cells_left_xy"])
            part += int(log.meta["cells_left_part_wiped"])
    if not gaps:
        return AimStats()
    return AimStats(aim_mm=float(np.median(gaps)), contact_mm=float(np.median(touch)),
                    part_wiped=part / left if left else None, trials=len(gaps))


def _modes(m: dict[str, int] | None) -> str:
    if m is None:
        return "--"
    return " / ".join(str(m.get(k, 0)) for k in ("stalled_on_surface", "stalled_off_surface", "unsafe"))


def _pm(mean: Any, std: Any, digits: int = 2) -> str:
    if mean is None:
        return "--"
    if std is None:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} $\\pm$ {std:.{digits}f}"


def _num(v: Any, digits: int = 2) -> str:
    return "--" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{digits}f}"


def _base(m: str) -> str:
    return m.split(" ")[0]


def _label(m: str) -> str:
    """Column label of a method key: ``scp`` -> ``SCP``, ``scp reregister=false`` -> ``SCP reregister=false``."""
    base, _, rest = m.partition(" ")
    return " ".join(x for x in (LABELS.get(base, base), rest) if x)


def checkpoint_option(checkpoint: str | None, task: str, robot: str) -> str | None:
    """``checkpoint=PATH`` for a checkpoint other than the task's default ``checkpoints/<task>-<robot>.pt``
    (PATH relative to the working directory when it lies below it, so that two policies of the same
    file name stay apart); None for the default or no checkpoint."""
    if not checkpoint:
        return None
    path = Path(str(checkpoint))
    if path.is_absolute():
        try:
            path = path.relative_to(Path.cwd())
        except ValueError:
            pass
    if path == Path("checkpoints") / f"{Path(str(task)).stem}-{robot}.pt":
        return None
    return f"checkpoint={path.as_posix()}"


def policy_options(cfg: dict[str, Any]) -> list[str]:
    """The policy settings a record's config or a spec names (``inference_steps=N``,
    ``action_horizon=N``; None, the default, names none)."""
    return [f"{k}={cfg[k]}" for k in ("inference_steps", "action_horizon") if cfg.get(k) is not None]


def method_key(r: dict[str, Any], with_checkpoint: bool = False) -> str:
    """A record's column: its method, followed by the method and controller options it ran with, the
    DDIM steps when not the checkpoint's (``inference_steps=N``), the action horizon when not the
    runner's (``action_horizon=N``) and, with ``with_checkpoint``, a
    checkpoint other than the task's default (:func:`checkpoint_option`)."""
    cfg = r.get("config") or {}
    opts = list(cfg.get("method_options") or []) + list(cfg.get("controller_options") or [])
    opts += policy_options(cfg)
    if with_checkpoint:
        ckpt = checkpoint_option(cfg.get("checkpoint"), str(r.get("task", "?")), str(r.get("robot", "iiwa14")))
        opts += [ckpt] if ckpt else []
    return " ".join([str(r.get("method", "?")), *map(str, opts)])


def setting_labels(entries: list[tuple[Path, str | None]]) -> list[list[str]] | None:
    """For evaluations (directory, method) that share one column, the settings of their
    ``resolved.json`` (what the task file and defaults gave) in which they differ, as ``KEY=VALUE``
    with the ``controller.`` / ``method.`` prefix left off (``tangential_stiffness=3000.0``): one
    list per entry, in order. None where one of them has no record."""
    from scp_wbc.config import flatten
    from scp_wbc.eval.loop_eval import RESOLVED_FILE, read_resolved

    flats = []
    for d, method in entries:
        rec = read_resolved(Path(d) / RESOLVED_FILE, method)
        if rec is None:
            return None
        flats.append({**flatten(rec.get("controller"), "controller"), **flatten(rec.get("method"), "method")})
    keys = sorted(k for k in set().union(*flats) if len({json.dumps(f.get(k)) for f in flats}) > 1)
    return [[f"{k.partition('.')[2]}={f.get(k)}" for k in keys] for f in flats]


def _task_key(r: dict[str, Any]) -> str:
    """A record's task row: the task, a robot other than the iiwa14, and its disturbances."""
    key = r.get("task", "?") if r.get("robot", "iiwa14") == "iiwa14" else f"{r.get('task')} ({r.get('robot')})"
    dist = (r.get("config") or {}).get("disturbances") or {}
    if dist:
        key += " [" + ", ".join(f"{k}={v}" for k, v in sorted(dist.items())) + "]"
    return key


def _sorted_methods(methods: list[str]) -> list[str]:
    return sorted(methods, key=lambda m: (METHOD_ORDER.index(_base(m)) if _base(m) in METHOD_ORDER else 99, m))


def task_table(task: str, rows: dict[str, tuple[Path, dict[str, Any]]]) -> str:
    """Markdown table of one task (columns: methods)."""
    methods = _sorted_methods(list(rows))
    head = "| | " + " | ".join(f"**{_label(m)}**" if m == "scp" else _label(m) for m in methods) + " |"
    sep = "|---|" + "---|" * len(methods)
    succ, awt, sp, so, acc, uns, n, fc, sd = [], [], [], [], [], [], [], [], []
    cleaned, modes, left, aim, part, unseen, lifted = [], [], [], [], [], [], []
    depth = pressed_depth(task.split(" ")[0])
    for m in methods:
        d, r = rows[m]
        logs = run_logs(d)  # read once for the rows below that come from the logs
        force, sae_depth = contact_stats(d, depth, logs)
        fc.append(_num(force, 1))
        sd.append(_num(sae_depth))
        succ.append(_pm(r.get("success_mean"), r.get("success_std")))
        am, asd = _group_stats(d)
        awt.append(_pm(am if am is not None else r.get("awt"), asd))
        sp.append(_num(r.get("sae_pos_mm")))
        so.append(_num(r.get("sae_ori_deg")))
        acc.append(_num(r.get("peak_acc")))
        uns.append(str(r.get("unsafe_events", "--")))
        n.append(str(r.get("trials", "--")))
        share, mode, med = failure_stats(d, r)
        cleaned.append(_num(None if share is None else 100.0 * share, 1))
        modes.append(_modes(mode))
        left.append(_num(med, 0))
        a = aim_stats(d, task.split(" ")[0], logs)
        aim.append("--" if a.aim_mm is None else f"{a.aim_mm:.0f} / {_num(a.contact_mm, 0)} ({a.trials})")
        part.append(_num(None if a.part_wiped is None else 100.0 * a.part_wiped, 0))
        k, rec, med_px = residue_stats(d)
        unseen.append(f"{k} of {rec} ({med_px:.0f} px)" if rec else "--")
        lifted.append(_came_back(logs))
    lines = [f"### {task}", "", head, sep,
             "| Succ $\\uparrow$ | " + " | ".join(succ) + " |",
             "| AWT $\\downarrow$ | " + " | ".join(awt) + " |",
             "| SAE pos (mm) $\\downarrow$ | " + " | ".join(sp) + " |",
             f"| SAE pos from the pressed depth (mm{_depth_note(depth)}) $\\downarrow$ | " + " | ".join(sd) + " |",
             "| SAE ori (deg) $\\downarrow$ | " + " | ".join(so) + " |",
             "| peak acc (m/s$^2$) $\\downarrow$ | " + " | ".join(acc) + " |",
             "| mean normal force in contact (N) | " + " | ".join(fc) + " |",
             "| unsafe events | " + " | ".join(uns) + " |",
             "| cells removed (%, all trials) | " + " | ".join(cleaned) + " |",
             "| failed trials: stalled on / off the surface, unsafe | " + " | ".join(modes) + " |",
             "| cells left by a failed trial (median) | " + " | ".join(left) + " |",
             "| closest aim / contact to a cell left (mm: intents, else reference / tool in contact; "
             "median of the failed trials with the data (count)) | "
             + " | ".join(aim) + " |",
             "| cells left that had some but not all of their passes (%) | " + " | ".join(part) + " |",
             "| failed trials whose residue the policy's cameras did not show at the end (of those "
             "that record it; median px showing it) | " + " | ".join(unseen) + " |",
             "| trials that lifted off the surface for 1 s or more with cells left: cleaned in the end / "
             "all (from the saved run logs) | " + " | ".join(lifted) + " |",
             "| trials | " + " | ".join(n) + " |", ""]
    return "\n".join(lines)


def _came_back(logs: list[Any]) -> str:
    """``cleaned / lifted`` over the run logs that lifted with cells left
    (:func:`~scp_wbc.eval.metrics.lifted_with_cells_left`); ``--`` without logs."""
    from scp_wbc.eval.metrics import lifted_with_cells_left, success

    if not logs:
        return "--"
    lifted = [log for log in logs if lifted_with_cells_left(log)]
    return f"{sum(success(log) for log in lifted)} / {len(lifted)}"


def _depth_note(depth: float | None) -> str:
    return "" if depth is None else f", $\\delta$ = {1e3 * depth:.1f}"


def select_logs(d: Path, per_group: int = 2, groups: int = 5) -> list[Path]:
    """The first ``per_group`` trial logs of the first ``groups`` groups in ``d/logs``."""
    pat = re.compile(r"g(\d+)_t(\d+)\.npz$")
    found: dict[int, list[tuple[int, Path]]] = defaultdict(list)
    for f in (d / "logs").glob("g*_t*.npz") if (d / "logs").is_dir() else []:
        m = pat.search(f.name)
        if m:
            found[int(m.group(1))].append((int(m.group(2)), f))
    out = []
    for g in sorted(found)[:groups]:
        out.extend(p for _, p in sorted(found[g])[:per_group])
    return out


def log_curves(log: Any, grid: np.ndarray) -> dict[str, np.ndarray]:
    """SAE (mm, deg), |acceleration| and curvature on ``grid`` (s since the first contact; NaN outside)."""
    from scp_wbc.eval.metrics import acceleration_profile, curvature_profile

    t = np.asarray(log.time, float)
    ic = np.asarray(log.in_contact, bool)
    if not ic.any():
        return {k: np.full(len(grid), np.nan) for k in ("sae_pos", "sae_ori", "acc", "curv")}
    t0 = t[np.argmax(ic)]
    tt = t - t0
    end = t[len(ic) - 1 - np.argmax(ic[::-1])] - t0

    def on_grid(x_t: np.ndarray, y: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        if mask is not None:
            y = np.where(mask, y, np.nan)
        out = np.interp(grid, x_t, y, left=np.nan, right=np.nan)
        out[grid > end] = np.nan
        return out

    sae_p = 1e3 * np.abs(np.asarray(log.surface_distance, float))
    sae_o = np.rad2deg(np.asarray(log.ori_error, float))
    ta, a = acceleration_profile(log)
    tc, k = curvature_profile(log)
    curv = np.interp(grid, tc - t0, k, left=np.nan, right=np.nan) if len(tc) > 1 else np.full(len(grid), np.nan)
    curv[grid > end] = np.nan
    return {"sae_pos": on_grid(tt, sae_p, ic), "sae_ori": on_grid(tt, sae_o, ic),
            "acc": on_grid(np.asarray(ta) - t0, a), "curv": curv}


def task_curves(rows: dict[str, tuple[Path, dict[str, Any]]], n_grid: int = 300
                ) -> tuple[np.ndarray, dict[str, dict[str, np.ndarray]], dict[str, int]]:
    """Per method: mean and std curves over the selected logs, and how many logs were used."""
    from scp_wbc.eval.log import RunLog

    logs = {m: [RunLog.load(p) for p in select_logs(d)] for m, (d, _) in rows.items()}
    durations = []
    for ls in logs.values():
        for lg in ls:
            ic = np.asarray(lg.in_contact, bool)
            if ic.any():
                t = np.asarray(lg.time)
                durations.append(t[len(ic) - 1 - np.argmax(ic[::-1])] - t[np.argmax(ic)])
    horizon = float(np.median(durations)) if durations else 1.0
    grid = np.linspace(0.0, max(horizon, 0.1), n_grid)
    out: dict[str, dict[str, np.ndarray]] = {}
    counts = {}
    for m, ls in logs.items():
        if not ls:
            continue
        curves = [log_curves(lg, grid) for lg in ls]
        stats = {}
        for key in ("sae_pos", "sae_ori", "acc", "curv"):
            Y = np.stack([c[key] for c in curves])
            with np.errstate(all="ignore"), _quiet():
                stats[key + "_mean"] = np.nanmean(Y, axis=0)
                stats[key + "_std"] = np.nanstd(Y, axis=0)
        out[m] = stats
        counts[m] = len(ls)
    return grid, out, counts


class _quiet:
    def __enter__(self):
        import warnings

        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        self._w.__exit__(*exc)


def plot_task(task: str, grid: np.ndarray, curves: dict[str, dict[str, np.ndarray]], counts: dict[str, int],
              out: Path) -> list[Path]:
    """Two PNGs: SAE (position, orientation) and acceleration / curvature, mean +- std bands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for name, keys, ylabels in (("sae", ("sae_pos", "sae_ori"), ("position SAE (mm)", "orientation SAE (deg)")),
                                ("acc", ("acc", "curv"), ("acceleration (m/s$^2$)", "curvature (1/m)"))):
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
        for ax, key, yl in zip(axes, keys, ylabels):
            for m in _sorted_methods(list(curves)):
                c = curves[m]
                mu, sd = c[key + "_mean"], c[key + "_std"]
                col = COLORS.get(m)  # a variant (method with options) takes the next colour of the cycle
                ax.plot(grid, mu, color=col, lw=1.4, label=f"{_label(m)} (n={counts[m]})")
                ax.fill_between(grid, mu - sd, mu + sd, color=col, alpha=0.18, lw=0)
            ax.set_xlabel("time since first contact (s)")
            ax.set_ylabel(yl)
            ax.grid(alpha=0.3)
            vals = np.concatenate([curves[m][key + "_mean"] for m in curves]) if curves else np.zeros(0)
            if key == "curv" and np.any(np.isfinite(vals) & (vals > 0)):
                ax.set_yscale("log")
        axes[0].legend(fontsize=8)
        fig.suptitle(f"{task}: mean $\\pm$ std over trajectories (2 per group)")
        fig.tight_layout()
        p = out / f"fig_{name}_{task}.png"
        fig.savefig(p, dpi=120)
        plt.close(fig)
        paths.append(p)
    return paths


def write_report(dirs: list[Path], out: Path) -> list[Path]:
    """Write ``out/report.md``, ``out/table_<task>.md``, ``out/fig_*.png``, ``out/results.json``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    found = find_results(dirs)
    by_task: dict[str, dict[str, tuple[Path, dict[str, Any]]]] = defaultdict(dict)
    # a column names its checkpoint only where one task holds a method run with several
    checkpoints: dict[tuple[str, str], set[str]] = defaultdict(set)
    for _, r in found:
        checkpoints[(_task_key(r), method_key(r))].add(str((r.get("config") or {}).get("checkpoint")))
    # and the settings its task file gave where one column would hold several evaluations
    columns: dict[tuple[str, str], list[tuple[Path, dict[str, Any]]]] = defaultdict(list)
    for d, r in found:
        key = _task_key(r)
        columns[(key, method_key(r, with_checkpoint=len(checkpoints[(key, method_key(r))]) > 1))].append((d, r))
    for (key, m), entries in columns.items():
        extra = setting_labels([(d, r.get("method")) for d, r in entries]) if len(entries) > 1 else None
        for (d, r), more in zip(entries, extra or [[]] * len(entries)):
            col = " ".join([m, *more])
            if col in by_task[key]:
                why = "with the same settings" if extra else "not told apart (one has no resolved.json)"
                raise ValueError(f"{key}, {_label(col)}: two evaluations ({by_task[key][col][0]} and {d}) {why}; "
                                 "give one of them")
            by_task[key][col] = (d, r)
    tasks = sorted(by_task, key=lambda t: (TASK_ORDER.index(t.split(" ")[0]) if t.split(" ")[0] in TASK_ORDER
                                           else 99, t))
    written: list[Path] = []
    md = ["# Results", "",
          "Succ: success rate, mean $\\pm$ std over groups (fixed stain layout per group). AWT: wipes per "
          "stained cell, successful trials only. SAE: surface-alignment error during contact. Figures: mean "
          "$\\pm$ std over the first 2 trials of each of the first 5 groups (the paper's 10 trajectories; "
          "fewer when fewer groups were run).", ""]
    records = []
    for task in tasks:
        rows = by_task[task]
        table = task_table(task, rows)
        slug = re.sub(r"[^A-Za-z0-9]+", "_", task).strip("_")
        tp = out / f"table_{slug}.md"
        tp.write_text(table)
        written.append(tp)
        md.append(table)
        grid, curves, counts = task_curves(rows)
        if curves:
            figs = plot_task(slug, grid, curves, counts, out)
            written.extend(figs)
            md.extend(f"![{p.stem}]({p.name})" for p in figs)
            md.append("")
        records.extend(r for _, r in rows.values())
    rp = out / "report.md"
    rp.write_text("\n".join(md) + "\n")
    (out / "results.json").write_text(json.dumps(records, indent=2, default=float))
    return [rp, out / "results.json", *written]
