"""Deployment copies of checkpoints: EMA weights only, no optimiser state (about 4x smaller)."""

from __future__ import annotations

from pathlib import Path

from scp_wbc.policy.checkpoint import load_checkpoint, save_checkpoint


def export_checkpoint(src: str | Path, dst: str | Path) -> Path:
    """Write ``dst``: the policy of ``src`` with its EMA weights as the model, no EMA copy, no
    optimiser or scheduler state. It loads with :func:`~scp_wbc.policy.checkpoint.load_policy`
    exactly like the training checkpoint (same config, normaliser, fingerprint, step, seed) but
    cannot resume training."""
    ck = load_checkpoint(src)
    policy = ck.deployed()
    extra = dict(ck.extra)
    extra["exported_from_step"] = ck.step
    return save_checkpoint(dst, policy, step=ck.step, seed=ck.seed, dataset_fingerprint=ck.dataset_fingerprint,
                           extra=extra)
