"""Visuomotor diffusion policy (paper Section II-C): encoders, denoisers, DDPM/DDIM, training.

Typical use::

    from scp_wbc.policy import load_policy
    policy = load_policy("runs/policy.pt")          # EMA weights, eval mode
    intents = policy.predict(obs_history, seed=0)    # 16 future tool poses (+ extras)
"""

import importlib
from typing import Any

#: public name -> defining module; imported on first use so that ``scp-wbc --help`` stays fast
_EXPORTS = {
    "CheckpointError": "checkpoint", "load_checkpoint": "checkpoint", "load_policy": "checkpoint",
    "save_checkpoint": "checkpoint", "PolicyConfig": "config", "apply_overrides": "config", "preset": "config",
    "DiffusionPolicy": "diffusion", "Intents": "intents", "Observation": "intents",
    "PolicyInputError": "intents", "PolicyOutputError": "intents",
}


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"scp_wbc.policy.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'scp_wbc.policy' has no attribute {name!r}")


__all__ = [
    "CheckpointError",
    "DiffusionPolicy",
    "Intents",
    "Observation",
    "PolicyConfig",
    "PolicyInputError",
    "PolicyOutputError",
    "apply_overrides",
    "load_checkpoint",
    "load_policy",
    "preset",
    "save_checkpoint",
]
