"""The policy's output record: T_p future tool poses (world frame) and optional extra channels."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scp_wbc.policy.rotation import quat_to_matrix


class PolicyOutputError(RuntimeError):
    """The network produced non-finite or degenerate actions; nothing is returned."""


class PolicyInputError(ValueError):
    """An observation history is malformed (missing camera, wrong shape, non-finite values)."""


@dataclass
class Observation:
    """One observation step.

    images: {camera: (H, W, 3) uint8}; tool_pos (3,) world m; tool_quat (4,) wxyz;
    joint_pos (n,) rad; force_est: estimated normal force, N.
    """

    images: dict[str, np.ndarray]
    tool_pos: np.ndarray
    tool_quat: np.ndarray
    joint_pos: np.ndarray
    force_est: float = 0.0


@dataclass
class Intents:
    """Predicted action intent A_t.

    positions (T_p, 3) world m and quats (T_p, 4) unit wxyz of the tool frame at t + dt*(i+1);
    dt: spacing, s (1 / image rate); action_horizon: how many to execute (T_a);
    force (T_p,) N, stiffness (T_p,) N/m, vt_offset (T_p, 3) world m, or None when not predicted;
    latency_ms: wall time of the prediction.
    """

    positions: np.ndarray
    quats: np.ndarray
    dt: float
    action_horizon: int
    latency_ms: float
    force: np.ndarray | None = None
    stiffness: np.ndarray | None = None
    vt_offset: np.ndarray | None = None
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def poses(self) -> np.ndarray:
        """(T_p, 4, 4) homogeneous world <- tool transforms."""
        out = np.tile(np.eye(4), (len(self.positions), 1, 1))
        out[:, :3, :3] = quat_to_matrix(self.quats)
        out[:, :3, 3] = self.positions
        return out

    @property
    def times(self) -> np.ndarray:
        """(T_p,) time offsets from the latest observation, s."""
        return self.dt * np.arange(1, len(self.positions) + 1)
