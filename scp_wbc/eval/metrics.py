"""The paper's metrics computed from a :class:`~scp_wbc.eval.log.RunLog`, for any method.

Definitions (all on the recorded stream, world frame, SI units unless the name says mm/deg):

- **success**: every stained cell was removed within the time budget and no unsafe event
  (over-force, a robot link touching the surface, a joint limit reached) occurred.
- **AWT** (average wipe times): the mean, over the cells that were stained at the start, of the
  number of wiping strokes it took to remove the cell: the distinct strokes whose tool footprint
  passed over the cell, with the tool in contact with the surface, while the cell was still
  stained (the stroke that removed it included; strokes without valid contact count too, later
  strokes over the clean cell do not). A *stroke* is one pass: it starts when the tool touches
  the surface and ends when contact is lost (> 50 ms) or the tangential motion reverses (turn of
  more than 90 deg), so a back-and-forth wipe over a spot counts two wipes. Removing every stain
  with one pass gives AWT = 1; stubborn stains (that need several valid passes), passes with bad
  contact and missed spots raise it. Reported for successful trials only (``None`` otherwise).
- **SAE** (surface-alignment error), over samples in contact: position SAE = |signed distance|
  of the tool contact point to the true surface (mm); orientation SAE = angle between the tool
  axis and its nominal axis on the true surface (deg; sponge: the inward normal; squeegee: the
  inward normal tilted by the nominal blade angle). Time series and mean / std / max.
- **acceleration profile**: norm of the tool's linear acceleration (m/s^2) from the recorded
  positions (Savitzky-Golay derivative, window ~0.1 s, cubic); summary peak and mean.
- **trajectory curvature**: ``|v x a| / |v|^3`` (1/m) where the tool speed exceeds ``v_min``;
  summary mean and 95th percentile.
- **contact-loss fraction**: fraction of the samples in which the method asked for contact
  (``contact_cmd``), excluding the first ``settle`` seconds after each request onset
  (touch-down), where the tool was not in contact.
- **peak force**: maximum ground-truth normal force (N).
- **failure mode** of a failed trial: ``unsafe`` (an unsafe event), else ``stalled_on_surface``
  when the tool was in contact for at least half of the time after the last cell it removed,
  else ``stalled_off_surface``; ``""`` for a successful trial. Beside it, the stained cells
  left at the end (``cells_left``) of the ``cells_initial`` stained at the start.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np
from scipy.signal import savgol_filter

from scp_wbc.eval.log import RunLog


def success(log: RunLog) -> bool:
    """All stain cells removed within the budget and no unsafe event."""
    if log.n_samples == 0:
        return False
    budget = float(log.meta.get("time_budget", np.inf))
    clean = int(log.stains_remaining[-1]) == 0
    t_clean = clean_time(log)
    return bool(clean and t_clean is not None and t_clean <= budget + 1e-9 and not log.events)


def clean_time(log: RunLog) -> float | None:
    """Episode time (s) of the first sample with no stain left; ``None`` if never clean."""
    idx = np.nonzero(np.asarray(log.stains_remaining) == 0)[0]
    return float(log.time[idx[0]]) if idx.size else None


def wipe_times(log: RunLog) -> float | None:
    """Mean wipes per initially stained cell (see module docstring); ``None`` without cells."""
    w = np.asarray(log.cell_wipes)
    return float(w.mean()) if w.size else None


def awt(logs: Sequence[RunLog]) -> float | None:
    """AWT over trials: mean of :func:`wipe_times` over the successful trials; ``None`` if none."""
    vals = [wipe_times(l) for l in logs if success(l)]
    vals = [v for v in vals if v is not None]
    return float(np.mean(vals)) if vals else None


@dataclass
class Summary:
    """Mean, standard deviation and maximum of a series (``nan`` when empty)."""

    mean: float
    std: float
    max: float
    n: int

    @staticmethod
    def of(x: np.ndarray) -> "Summary":
        x = np.asarray(x, float)
        if x.size == 0:
            return Summary(float("nan"), float("nan"), float("nan"), 0)
        return Summary(float(x.mean()), float(x.std()), float(x.max()), int(x.size))


def sae_series(log: RunLog) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(time, position error mm, orientation error deg)`` over the samples in contact."""
    m = np.asarray(log.in_contact, bool)
    return (np.asarray(log.time)[m], 1e3 * np.abs(np.asarray(log.surface_distance)[m]),
            np.rad2deg(np.asarray(log.ori_error)[m]))


def sae(log: RunLog) -> tuple[Summary, Summary]:
    """Position (mm) and orientation (deg) SAE summaries during contact."""
    _, p, o = sae_series(log)
    return Summary.of(p), Summary.of(o)


def _derivatives(log: RunLog, window_s: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(log.time, float)
    p = np.asarray(log.tool_pos, float)
    if len(t) < 5:
        return np.zeros_like(p), np.zeros_like(p)
    dt = float(np.median(np.diff(t)))
    w = max(5, int(round(window_s / dt)) | 1)
    if w > len(t):
        w = len(t) if len(t) % 2 == 1 else len(t) - 1
    order = min(3, w - 1)
    v = savgol_filter(p, w, order, deriv=1, delta=dt, axis=0)
    a = savgol_filter(p, w, order, deriv=2, delta=dt, axis=0)
    # the half-windows at both ends are polynomial extrapolations that overshoot when an episode
    # stops while moving: hold the first / last fully windowed value there instead
    h = w // 2
    if len(t) > 2 * h + 1:
        for arr in (v, a):
            arr[:h] = arr[h]
            arr[-h:] = arr[-h - 1]
    return v, a


def acceleration_profile(log: RunLog, window_s: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """``(time, |a| m/s^2)`` of the tool's linear acceleration."""
    _, a = _derivatives(log, window_s)
    return np.asarray(log.time), np.linalg.norm(a, axis=1)


def curvature_profile(log: RunLog, v_min: float = 0.01, window_s: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """``(time, curvature 1/m)`` of the tool path where its speed exceeds ``v_min`` m/s."""
    v, a = _derivatives(log, window_s)
    s = np.linalg.norm(v, axis=1)
    m = s > v_min
    k = np.linalg.norm(np.cross(v[m], a[m]), axis=1) / s[m] ** 3
    return np.asarray(log.time)[m], k


def contact_loss_fraction(log: RunLog, settle: float = 0.3) -> float:
    """Fraction of requested-contact samples (after ``settle`` s from each onset) without contact."""
    cmd = np.asarray(log.contact_cmd, bool)
    t = np.asarray(log.time, float)
    if not cmd.any():
        return 0.0
    onset_t = np.full(len(t), -np.inf)
    last = -np.inf
    prev = False
    for i, c in enumerate(cmd):
        if c and not prev:
            last = t[i]
        onset_t[i] = last
        prev = c
    m = cmd & (t - onset_t >= settle)
    if not m.any():
        return 0.0
    return float(np.mean(~np.asarray(log.in_contact, bool)[m]))


def touchdown_speeds(log: RunLog) -> np.ndarray:
    """Speed (m/s, > 0 into the surface) at which the tool met the surface, one per contact
    onset: the drop of ``surface_distance`` from the last record before the contact to the
    first one in it, over their time step."""
    c = np.asarray(log.in_contact, bool)
    if len(c) < 2:
        return np.zeros(0)
    d, t = np.asarray(log.surface_distance, float), np.asarray(log.time, float)
    on = np.flatnonzero(c[1:] & ~c[:-1]) + 1
    return (d[on - 1] - d[on]) / (t[on] - t[on - 1])


FAILURE_MODES = ("unsafe", "stalled_on_surface", "stalled_off_surface")


def last_removal_time(log: RunLog) -> float:
    """Episode time (s) of the last change of the stained-cell count (0 if nothing was removed)."""
    s = np.asarray(log.stains_remaining)
    if s.size == 0:
        return 0.0
    changed = np.nonzero(s != s[-1])[0]
    return float(log.time[changed[-1] + 1]) if changed.size else float(log.time[0])


def failure_mode(log: RunLog, contact_share: float = 0.5) -> str:
    """Why a trial failed (see the module docstring); ``""`` for a successful trial."""
    if success(log):
        return ""
    if log.events:
        return "unsafe"
    t = np.asarray(log.time, float)
    after = t >= last_removal_time(log)
    c = np.asarray(log.in_contact, bool)[after]
    return "stalled_on_surface" if c.size and float(c.mean()) >= contact_share else "stalled_off_surface"


def lifted_with_cells_left(log: RunLog, min_off: float = 1.0) -> bool:
    """Whether the tool, after its first contact, stayed off the surface for ``min_off`` s or more
    while stained cells were left: the trial had to come back to them (with :func:`success`, it did)."""
    t = np.asarray(log.time, float)
    c = np.asarray(log.in_contact, bool)
    left = np.asarray(log.stains_remaining) > 0
    if not c.any():
        return False
    off = ~c & left
    off[: int(np.argmax(c))] = False
    edges = np.diff(np.concatenate([[0], off.astype(np.int8), [0]]))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]  # spells off[starts:ends]
    return bool(np.any(t[np.minimum(ends, len(t) - 1)] - t[starts] >= min_off))


@dataclass
class TrialOutcome:
    """How a trial ended: success, stained cells at the start and at the end, failure mode."""

    success: bool
    cells_initial: int
    cells_left: int
    failure: str


def trial_outcome(log: RunLog) -> TrialOutcome:
    """The :class:`TrialOutcome` of one run log (a log without samples removed nothing)."""
    n0 = int(log.meta.get("n_cells", log.stains_remaining[0] if log.n_samples else 0))
    n1 = int(log.stains_remaining[-1]) if log.n_samples else n0
    return TrialOutcome(success(log), n0, n1, failure_mode(log))


def failure_summary(trials: Sequence[Any]) -> dict[str, Any]:
    """``failures`` (failed trials per failure mode), ``cells_left_median`` (median stained cells
    left by the failed trials) and ``cleaned_fraction`` (mean share of cells removed) over trials
    carrying ``success``, ``failure``, ``cells_initial`` and ``cells_left`` (:class:`TrialOutcome`
    or :class:`TrialMetrics`); all ``None`` unless every trial recorded them (a resumed
    evaluation may mix trials written before the fields existed)."""
    if not trials or any(m.failure is None or m.cells_left is None for m in trials):
        return {"failures": None, "cells_left_median": None, "cleaned_fraction": None}
    failed = [m for m in trials if not m.success and m.failure]
    recorded = [m for m in trials if m.cells_initial]
    return {"failures": {k: sum(m.failure == k for m in failed) for k in FAILURE_MODES} if failed else {},
            "cells_left_median": float(np.median([m.cells_left for m in failed])) if failed else None,
            "cleaned_fraction": float(np.mean([1.0 - m.cells_left / m.cells_initial for m in recorded]))
            if recorded else None}


def peak_force(log: RunLog) -> float:
    """Maximum ground-truth normal force, N."""
    f = np.asarray(log.force_gt, float)
    return float(f.max()) if f.size else 0.0


@dataclass
class TrialMetrics:
    """Scalar metrics of one trial."""

    success: bool
    wipe_times: float | None
    clean_time: float | None
    sae_pos_mm: float
    sae_pos_max_mm: float
    sae_ori_deg: float
    sae_ori_max_deg: float
    peak_acc: float
    mean_acc: float
    curvature_mean: float
    curvature_p95: float
    contact_loss: float
    peak_force: float
    unsafe_events: int
    cells_initial: int | None = None
    cells_left: int | None = None
    failure: str | None = None
    residue_px: int | None = None

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def residue_pixels(log: RunLog) -> int | None:
    """Pixels of the policy's camera images (inside its centre crop) that showed the stain a
    failed trial left, at its end: the largest over the cameras (:mod:`scp_wbc.eval.residue`);
    None when the trial left nothing or the log does not record it (a method without cameras,
    an older log)."""
    views = log.meta.get("residue_views")
    if not views or success(log):
        return None
    return int(max(int(v.get("in_crop", v["pixels"])) for v in views))


def trial_metrics(log: RunLog) -> TrialMetrics:
    """All scalar metrics of one run log."""
    sp, so = sae(log)
    _, acc = acceleration_profile(log)
    _, k = curvature_profile(log)
    out = trial_outcome(log)
    return TrialMetrics(
        success=success(log), wipe_times=wipe_times(log), clean_time=clean_time(log),
        sae_pos_mm=sp.mean, sae_pos_max_mm=sp.max, sae_ori_deg=so.mean, sae_ori_max_deg=so.max,
        peak_acc=float(acc.max()) if acc.size else 0.0, mean_acc=float(acc.mean()) if acc.size else 0.0,
        curvature_mean=float(k.mean()) if k.size else float("nan"),
        curvature_p95=float(np.percentile(k, 95)) if k.size else float("nan"),
        contact_loss=contact_loss_fraction(log), peak_force=peak_force(log), unsafe_events=len(log.events),
        cells_initial=out.cells_initial, cells_left=out.cells_left, failure=out.failure,
        residue_px=residue_pixels(log))


def residue_unseen(trials: Sequence[Any]) -> int | None:
    """How many failed trials (records with ``success``, ``cells_left`` and ``residue_px``) left a
    residue that no policy camera showed at the end; None unless every trial that left cells
    recorded ``residue_px`` (a trial failed clean, by an unsafe event, has nothing to show)."""
    failed = [m for m in trials if not m.success and getattr(m, "cells_left", None) != 0]
    if any(getattr(m, "residue_px", None) is None for m in failed):
        return None
    return int(sum(int(m.residue_px) == 0 for m in failed))


def _nanmean(xs: Sequence[float]) -> float | None:
    a = np.asarray([x for x in xs if x is not None], float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else None


def _nanmedian(xs: Sequence[float]) -> float | None:
    a = np.asarray([x for x in xs if x is not None], float)
    a = a[np.isfinite(a)]
    return float(np.median(a)) if a.size else None


def aggregate(groups: Sequence[Sequence[TrialMetrics]]) -> dict[str, Any]:
    """Paper-style summary over groups of trials (fixed stain layout per group).

    ``success_mean`` / ``success_std``: mean and std over groups of the per-group success rate;
    ``awt``: mean wipe times over successful trials (``None`` if none); SAE means are over all
    trials' in-contact means; ``peak_acc`` the mean over trials of each trial's peak (m/s^2),
    ``peak_acc_median`` their median (a few lift-off spikes move the mean);
    ``failures``, ``cells_left_median``, ``cleaned_fraction``: see :func:`failure_summary`;
    ``residue_unseen``: failed trials whose residue no policy camera showed at the end
    (``residue_px == 0``), None unless every failed trial recorded it.
    """
    rates = [float(np.mean([m.success for m in g])) for g in groups if len(g)]
    flat = [m for g in groups for m in g]
    return {
        "success_mean": float(np.mean(rates)) if rates else 0.0,
        "success_std": float(np.std(rates)) if rates else 0.0,
        "awt": _nanmean([m.wipe_times for m in flat if m.success]),
        "sae_pos_mm": _nanmean([m.sae_pos_mm for m in flat]),
        "sae_ori_deg": _nanmean([m.sae_ori_deg for m in flat]),
        "peak_acc": _nanmean([m.peak_acc for m in flat]),
        "peak_acc_median": _nanmedian([m.peak_acc for m in flat]),
        "curvature_mean": _nanmean([m.curvature_mean for m in flat]),
        "contact_loss": _nanmean([m.contact_loss for m in flat]),
        "peak_force": _nanmean([m.peak_force for m in flat]),
        "clean_time": _nanmean([m.clean_time for m in flat if m.success]),
        "unsafe_events": int(sum(m.unsafe_events for m in flat)),
        **failure_summary(flat),
        "residue_unseen": residue_unseen(flat),
        "trials": len(flat),
        "groups": len(rates),
    }
