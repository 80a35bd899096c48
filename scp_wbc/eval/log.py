"""Run log of one episode: the time series every metric is computed from.

Arrays are sampled at the recording rate (e.g. 120 Hz) and share the leading time axis ``T``.
World frame, SI units. Saved as a compressed ``.npz`` with the metadata as a JSON string.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from scp_wbc.config import json_default

#: Per-sample arrays of a :class:`RunLog` (name -> trailing shape description).
SERIES = ("time", "q", "dq", "tau", "tool_pos", "tool_quat", "force_est", "force_gt", "in_contact",
          "contact_cmd", "stroke_id", "stains_remaining", "surface_distance", "ori_error")
#: Per-sample arrays a log may lack (older logs, runners that do not record them): name -> width.
OPTIONAL_SERIES = {"ref_pos": 3, "ref_quat": 4}


class RunLogError(ValueError):
    """A run log is inconsistent or a file is not a run log."""


@dataclass
class RunLog:
    """Time series of one episode plus per-cell stain statistics.

    Attributes:
        time: (T,) episode time, s.
        q, dq, tau: (T, n) joint positions rad, velocities rad/s, measured torques N m.
        tool_pos: (T, 3) tool contact point, world, m. tool_quat: (T, 4) tool orientation wxyz.
        force_est: (T,) normal force estimated by the controller's observer, N.
        force_gt: (T,) ground-truth normal force from the simulator, N.
        in_contact: (T,) tool touches the surface. contact_cmd: (T,) the method asked for contact.
        stroke_id: (T,) index of the wiping stroke the sample belongs to, -1 outside strokes.
        stains_remaining: (T,) stained cells left.
        surface_distance: (T,) signed distance of the tool point to the true surface, m (+ = free side).
        ori_error: (T,) angle between the tool axis and its nominal axis on the true surface
            (sponge: ``-normal``; squeegee: ``-normal`` tilted by the nominal blade angle), rad.
        cell_wipes: (C,) for each initially stained cell, the number of distinct strokes whose
            footprint passed over it in contact while it was still stained (until removed).
        events: unsafe events ``[{kind, time, detail}]``.
        meta: task, robot, method, seed, n_cells, time_budget, clean_time, cells_left_xy (the
            remaining stained cells' centres, surface-local (x, y) m), cells_left_part_wiped (how
            many of them had some but not all of their passes), ...
        ref_pos, ref_quat: (T, 3) position m and (T, 4) orientation wxyz of the reference sent to
            the controller, world (closed-loop runs; None where the runner did not record them).
    """

    time: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    tool_pos: np.ndarray
    tool_quat: np.ndarray
    force_est: np.ndarray
    force_gt: np.ndarray
    in_contact: np.ndarray
    contact_cmd: np.ndarray
    stroke_id: np.ndarray
    stains_remaining: np.ndarray
    surface_distance: np.ndarray
    ori_error: np.ndarray
    cell_wipes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    events: list[dict[str, Any]] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
    ref_pos: np.ndarray | None = None
    ref_quat: np.ndarray | None = None

    def __post_init__(self) -> None:
        T = len(np.asarray(self.time))
        for name in SERIES:
            a = np.asarray(getattr(self, name))
            if a.shape[:1] != (T,):
                raise RunLogError(f"RunLog.{name}: expected {T} samples, got shape {a.shape}")
            setattr(self, name, a)
        for name, width in OPTIONAL_SERIES.items():
            a = getattr(self, name)
            if a is not None:
                a = np.asarray(a, float)
                if a.shape != (T, width):
                    raise RunLogError(f"RunLog.{name}: expected shape ({T}, {width}), got {a.shape}")
                setattr(self, name, a)
        self.cell_wipes = np.asarray(self.cell_wipes, np.int32).reshape(-1)

    @property
    def n_samples(self) -> int:
        return len(self.time)

    def save(self, path: str | Path) -> Path:
        """Write ``path`` (.npz); returns the path written."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {name: np.asarray(getattr(self, name)) for name in SERIES}
        arrays["cell_wipes"] = self.cell_wipes
        arrays.update({name: getattr(self, name) for name in OPTIONAL_SERIES if getattr(self, name) is not None})
        arrays["_json"] = np.array(json.dumps({"events": self.events, "meta": self.meta}, default=json_default))
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(tmp, **arrays)
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "RunLog":
        """Read a log written by :meth:`save`."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                extra = json.loads(str(z["_json"]))
                kw = {name: z[name] for name in SERIES}
                kw["cell_wipes"] = z["cell_wipes"]
                kw.update({name: z[name] for name in OPTIONAL_SERIES if name in z.files})
        except (OSError, KeyError, ValueError) as exc:
            raise RunLogError(f"{path}: not a run log ({exc})") from exc
        return cls(**kw, events=extra["events"], meta=extra["meta"])

    def field_names(self) -> list[str]:
        return [f.name for f in fields(self)]

