"""A stand-in policy that replays a recorded run as intents, optionally with noise.

It predicts, at observation time t, the recorded tool poses at t + 0.1 (i + 1) s, i < 16
(what a perfect policy trained on that run would output), plus Gaussian noise: ``noise`` m
per intent and ``offset_noise`` m per prediction (a whole-segment shift, like the sample-to-
sample randomness of a diffusion policy). ACP's channels come from the recorded force with
Hou et al.'s labels. Used to compare the execution methods on identical intents, isolating
execution from learning. The runner tells it the time through :meth:`set_time`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scp_wbc import quaternion as qt
from scp_wbc.policy.intents import Intents


class ReplayPolicy:
    """Intents from a :class:`~scp_wbc.eval.log.RunLog` (world frame)."""

    def __init__(self, log: Any, *, noise: float = 0.0, offset_noise: float = 0.0, seed: int = 0,
                 horizon: int = 16, dt: float = 0.1, k_max: float = 1000.0, k_min: float = 200.0,
                 f_low: float = 2.0, f_high: float = 15.0) -> None:
        self.t_log = np.asarray(log.time, float)
        self.p_log = np.asarray(log.tool_pos, float)
        self.q_log = qt.make_continuous(np.asarray(log.tool_quat, float))
        self.f_log = np.asarray(log.force_est, float)
        self.noise, self.offset_noise = float(noise), float(offset_noise)
        self.rng = np.random.default_rng(seed)
        self.horizon, self.dt = int(horizon), float(dt)
        self.k = (k_max, k_min, f_low, f_high)
        self.t = 0.0
        self.camera_names: list[str] = []

    class _Meta:
        cameras: list[str] = []

    shape_meta = _Meta()

    def set_time(self, t: float) -> None:
        self.t = float(t)

    def predict(self, obs_history: Any, seed: int | None = None) -> Intents:
        ts = self.t + self.dt * np.arange(1, self.horizon + 1)
        pos = np.stack([np.interp(ts, self.t_log, self.p_log[:, i]) for i in range(3)], axis=1)
        q = np.stack([np.interp(ts, self.t_log, self.q_log[:, i]) for i in range(4)], axis=1)
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        pos = pos + self.noise * self.rng.standard_normal(pos.shape) + self.offset_noise * self.rng.standard_normal(3)
        f = np.interp(ts, self.t_log, self.f_log)
        k_max, k_min, f_low, f_high = self.k
        k = k_max + (k_min - k_max) * np.clip((f - f_low) / (f_high - f_low), 0.0, 1.0)
        z = qt.quat_to_matrix(q)[:, :, 2]
        return Intents(positions=pos, quats=q, dt=self.dt, action_horizon=8, latency_ms=0.0, force=f, stiffness=k,
                       vt_offset=z * (f / k)[:, None])
