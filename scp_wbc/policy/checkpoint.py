"""Policy checkpoints: weights, EMA weights, normaliser, config and provenance in one file.

A checkpoint is a ``torch.save`` dict (loaded with ``weights_only=True``) holding
``format``, ``version`` (scp_wbc.__version__), ``config`` (plain dict), ``shape_meta``,
``model`` and ``ema`` state dicts (the normaliser is part of both), ``step``, ``seed``,
``dataset_fingerprint`` and optionally optimiser / LR-scheduler state for resuming.
Files are written to a temporary name and renamed, so a crash never leaves a half file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

import scp_wbc
from scp_wbc.config import ConfigError
from scp_wbc.policy.config import PolicyConfig, config_diff, config_from_dict
from scp_wbc.policy.dataset import ShapeMeta
from scp_wbc.policy.diffusion import DiffusionPolicy

FORMAT = "scp-wbc/policy-checkpoint/1"


class CheckpointError(ConfigError):
    """A checkpoint file is missing, corrupt, or incompatible with what was asked for."""


@dataclass
class Checkpoint:
    """Loaded checkpoint contents (``policy`` carries the training weights, ``ema_policy`` the average)."""

    config: PolicyConfig
    shape_meta: ShapeMeta
    policy: DiffusionPolicy
    ema_policy: DiffusionPolicy | None
    step: int
    seed: int
    dataset_fingerprint: str
    version: str
    ema_step_count: int = 0
    optimizer: dict | None = None
    lr_scheduler: dict | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def deployed(self, use_ema: bool = True) -> DiffusionPolicy:
        """The policy to run: the EMA weights when present and ``use_ema``, else the training weights."""
        return self.ema_policy if (use_ema and self.ema_policy is not None) else self.policy


def save_checkpoint(path: str | Path, policy: DiffusionPolicy, *, ema_policy: DiffusionPolicy | None = None,
                    ema_step_count: int = 0, step: int = 0, seed: int = 0, dataset_fingerprint: str = "",
                    optimizer: torch.optim.Optimizer | None = None, lr_scheduler: Any = None,
                    extra: dict[str, Any] | None = None) -> Path:
    """Write a checkpoint atomically to ``path`` and return it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {
        "format": FORMAT,
        "version": scp_wbc.__version__,
        "config": policy.cfg.to_dict(),
        "shape_meta": policy.shape_meta.to_dict(),
        "model": {k: v.detach().cpu() for k, v in policy.state_dict().items()},
        "ema": None if ema_policy is None else {k: v.detach().cpu() for k, v in ema_policy.state_dict().items()},
        "ema_step_count": int(ema_step_count),
        "step": int(step),
        "seed": int(seed),
        "dataset_fingerprint": str(dataset_fingerprint),
        "optimizer": None if optimizer is None else optimizer.state_dict(),
        "lr_scheduler": None if lr_scheduler is None else lr_scheduler.state_dict(),
        "extra": dict(extra or {}),
    }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(path: str | Path, expected_config: PolicyConfig | None = None,
                    map_location: str | torch.device = "cpu") -> Checkpoint:
    """Load a checkpoint.

    Args:
        path: checkpoint file.
        expected_config: when given, the stored config must equal it (else CheckpointError listing
            the differing keys).
        map_location: device for the tensors.

    Raises:
        CheckpointError: missing or corrupt file, wrong format, other config, mismatched weights.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many types for truncated / foreign files
        raise CheckpointError(f"{path}: not a readable checkpoint (corrupt or truncated file: "
                              f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from exc
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        fmt = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise CheckpointError(f"{path}: not an scp-wbc policy checkpoint (format {fmt!r}, expected {FORMAT!r})")
    try:
        cfg = config_from_dict(state["config"], f"{path}:config")
        sm = ShapeMeta(**state["shape_meta"])
    except (ConfigError, TypeError) as exc:
        raise CheckpointError(f"{path}: stored config is invalid for this code version "
                              f"(checkpoint {state.get('version')}, code {scp_wbc.__version__}): {exc}") from exc
    if expected_config is not None:
        diff = config_diff(expected_config, cfg)
        if diff:
            raise CheckpointError(f"{path}: checkpoint was trained with config {cfg.name!r} differing in "
                                  f"{diff[:8]}{' ...' if len(diff) > 8 else ''}; expected config {expected_config.name!r}")
    policy = _build(path, cfg, sm, state["model"])
    ema = _build(path, cfg, sm, state["ema"]) if state.get("ema") is not None else None
    return Checkpoint(config=cfg, shape_meta=sm, policy=policy, ema_policy=ema, step=int(state["step"]),
                      seed=int(state["seed"]), dataset_fingerprint=str(state["dataset_fingerprint"]),
                      version=str(state["version"]), ema_step_count=int(state.get("ema_step_count", 0)),
                      optimizer=state.get("optimizer"), lr_scheduler=state.get("lr_scheduler"),
                      extra=dict(state.get("extra") or {}))


def load_policy(path: str | Path, use_ema: bool = True, device: str | torch.device = "cpu") -> DiffusionPolicy:
    """The policy (EMA weights when present and ``use_ema``) of a checkpoint, in eval mode on ``device``."""
    return load_checkpoint(path).deployed(use_ema).to(device).eval()


def _build(path: Path, cfg: PolicyConfig, sm: ShapeMeta, state: dict) -> DiffusionPolicy:
    pol = DiffusionPolicy(cfg, sm)
    try:
        pol.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"{path}: weights do not match the stored config: {str(exc).splitlines()[0]}") from exc
    return pol.eval()
