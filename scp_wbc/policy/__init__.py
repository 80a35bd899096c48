"""Visuomotor diffusion policy (paper Section II-C): encoders, denoisers, DDPM/DDIM, training.

Typical use::

    from scp_wbc.policy import load_policy
    policy = load_policy("runs/policy.pt")          # EMA weights, eval mode
    intents = policy.predict(obs_history, seed=0)    # 16 future tool poses (+ extras)
"""

from scp_wbc.policy.checkpoint import CheckpointError, load_checkpoint, load_policy, save_checkpoint
from scp_wbc.policy.config import PolicyConfig, apply_overrides, preset
from scp_wbc.policy.diffusion import DiffusionPolicy
from scp_wbc.policy.intents import Intents, Observation, PolicyInputError, PolicyOutputError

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
