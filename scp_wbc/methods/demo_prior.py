"""What SCP takes from the demonstrations besides the policy: the surface encoding and the force.

``DemoPrior`` holds the :class:`~scp_wbc.surface.SurfaceModel` fitted from the contact poses
D = {(p_i, q_i)} of a demonstration dataset (Section II-B) and the force reference, the median
estimated normal force over the in-contact samples (N). It is cached next to a checkpoint as
``<checkpoint stem>.surface.npz`` + ``<checkpoint stem>.prior.json`` so a run does not need the
dataset.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np


#: Ridge of the kernel-weight fit. Demonstrations cover the surface in lanes; the fit's own
#: default (1e-3) then follows the sponge's compression noise between lanes and tilts the normal
#: by tens of degrees (2 whiteboard episodes: median 35 deg), 0.1 keeps it within a few degrees.
DEFAULT_RIDGE = 0.1


class DemoPriorError(ValueError):
    """No usable contact data, or no prior file / dataset to build one from."""


@dataclass
class DemoPrior:
    """Surface model fitted on demonstration contact poses plus the median contact force (N)."""

    surface: Any  # scp_wbc.surface.SurfaceModel
    force_ref: float
    n_points: int
    source: str = ""

    def save(self, stem: str | Path) -> tuple[Path, Path]:
        """Write ``<stem>.surface.npz`` and ``<stem>.prior.json``."""
        stem = Path(stem)
        s_path = stem.with_name(stem.name + ".surface.npz")
        j_path = stem.with_name(stem.name + ".prior.json")
        s_path.parent.mkdir(parents=True, exist_ok=True)
        self.surface.save(s_path)
        j_path.write_text(json.dumps({"schema": "scp-wbc/demo-prior/1", "force_ref": self.force_ref,
                                      "n_points": self.n_points, "source": self.source}, indent=1))
        return s_path, j_path

    @classmethod
    def load(cls, stem: str | Path) -> "DemoPrior":
        from scp_wbc.surface import SurfaceModel

        stem = Path(stem)
        s_path = stem.with_name(stem.name + ".surface.npz")
        j_path = stem.with_name(stem.name + ".prior.json")
        if not (s_path.is_file() and j_path.is_file()):
            raise DemoPriorError(f"no demonstration prior at {s_path} / {j_path}")
        meta = json.loads(j_path.read_text())
        if meta.get("schema") != "scp-wbc/demo-prior/1":
            raise DemoPriorError(f"{j_path}: not a demonstration prior file")
        return cls(SurfaceModel.load(s_path), float(meta["force_ref"]), int(meta.get("n_points", 0)),
                   str(meta.get("source", "")))


def contact_data(path: str | Path, *, max_points: int = 6000, force_min: float = 1.0,
                 seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """In-contact tool poses and forces of a dataset: ``(points (M,3), quats (M,4), force (M,))``.

    A sample counts as contact when ``in_contact`` is set and the estimated normal force exceeds
    ``force_min`` N. At most ``max_points`` samples are kept (uniform random subset, seeded).
    """
    from scp_wbc.data.replay_buffer import ReplayBuffer

    buf = ReplayBuffer.open(path, "r")
    if buf.n_episodes == 0:
        raise DemoPriorError(f"{path}: the dataset holds no episode")
    pos = buf.read_low_dim("tool_pos").astype(float)
    quat = buf.read_low_dim("tool_quat").astype(float)
    force = buf.read_low_dim("force_est").astype(float).reshape(-1)
    contact = buf.read_low_dim("in_contact").astype(bool).reshape(-1)
    m = contact & (force > force_min)
    if m.sum() < 10:
        raise DemoPriorError(f"{path}: only {int(m.sum())} in-contact samples; cannot encode the surface")
    idx = np.flatnonzero(m)
    if len(idx) > max_points:
        idx = np.sort(np.random.default_rng(seed).choice(idx, max_points, replace=False))
    return pos[idx], quat[idx], force[idx]


def fit_demo_prior(path: str | Path, *, surface_config: Any = None, max_points: int = 6000,
                   seed: int = 0) -> DemoPrior:
    """Fit the surface encoding and the force reference from a demonstration dataset.

    The force reference is the median in-contact normal force; the surface is fitted on the
    samples whose force is within 40 % of it (steady wiping, consistent compression), with
    ``SurfaceConfig(ridge=DEFAULT_RIDGE)`` unless ``surface_config`` is given.
    """
    from scp_wbc.surface import SurfaceConfig, SurfaceModel

    p, q, f = contact_data(path, max_points=max_points, seed=seed)
    f_med = float(np.median(f))
    steady = np.abs(f - f_med) <= 0.4 * f_med  # drop touch-down / lift-off samples (other compression)
    if steady.sum() >= 10:
        p_fit, q_fit = p[steady], q[steady]
    else:
        p_fit, q_fit = p, q
    model = SurfaceModel.fit(p_fit, q_fit, surface_config or SurfaceConfig(ridge=DEFAULT_RIDGE))
    return DemoPrior(surface=model, force_ref=f_med, n_points=len(p_fit), source=str(path))


def prior_for_checkpoint(checkpoint: str | Path, demos: str | Path | None = None, *,
                         refit: bool = False) -> DemoPrior:
    """The prior stored next to ``checkpoint``; built from ``demos`` (and cached) when absent."""
    stem = Path(checkpoint).with_suffix("")
    if not refit:
        try:
            return DemoPrior.load(stem)
        except DemoPriorError:
            if demos is None:
                raise
    if demos is None:
        raise DemoPriorError(f"no demonstration prior next to {checkpoint} and no --demos dataset to fit one")
    prior = fit_demo_prior(demos)
    try:
        prior.save(stem)
    except OSError:
        pass
    return prior
