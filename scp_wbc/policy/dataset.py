"""Training samples for the diffusion policy, drawn at the image rate from a replay buffer.

Sample k (an image index inside episode e) has
  * observations at image indices k-T_o+1 .. k (images, and low-dim at ``obs_index``),
    padded at the episode start by repeating the first one;
  * action targets at image indices k+1 .. k+T_p (the low-dim tool poses aligned with those
    images), padded at the episode end by repeating the last one.
An action vector is [tool position (3, world m), 6-D rotation (6), extras], the extras being
``force`` (estimated normal force, N), ``stiffness`` (ACP label, N/m) and ``vt_offset``
(ACP virtual-target offset, world m): ``k = interp(f, [f_low, f_high], [k_max, k_min])`` and
``offset = (f / k) * z_tool`` (the tool +z axis approximates the inward surface normal).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from scp_wbc.config import ConfigError
from scp_wbc.data.replay_buffer import ReplayBuffer
from scp_wbc.policy.config import AcpLabelConfig, PolicyConfig
from scp_wbc.policy.rotation import quat_to_matrix


def acp_labels(force: np.ndarray, tool_quat: np.ndarray, cfg: AcpLabelConfig) -> tuple[np.ndarray, np.ndarray]:
    """ACP labels from normal force (N,) N and tool orientation (N, 4) wxyz.

    Returns:
        stiffness (N,) N/m and virtual-target offset (N, 3) world m (along tool +z).
    """
    f = np.maximum(np.asarray(force, dtype=np.float64), 0.0)
    k = np.interp(f, [cfg.f_low, cfg.f_high], [cfg.k_max, cfg.k_min])
    z_tool = quat_to_matrix(tool_quat)[..., :, 2]
    return k, (f / k)[:, None] * z_tool


def split_episodes(n_episodes: int, val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """Random split of episode indices into (train, val); at least one of each when possible."""
    if n_episodes < 1:
        raise ConfigError("dataset has no episodes")
    order = np.random.default_rng(seed).permutation(n_episodes)
    n_val = int(round(val_fraction * n_episodes))
    if val_fraction > 0 and n_episodes >= 2:
        n_val = min(max(n_val, 1), n_episodes - 1)
    else:
        n_val = 0
    return sorted(int(i) for i in order[n_val:]), sorted(int(i) for i in order[:n_val])


@dataclass
class ShapeMeta:
    """What the network expects: camera names, proprio layout and the image rate."""

    cameras: list[str]
    proprio_keys: list[str]
    n_joints: int
    image_hz: float

    def _sizes(self) -> dict[str, int]:
        return {"tool_pos": 3, "tool_rot6d": 6, "joint_pos": self.n_joints, "force_est": 1}

    @property
    def proprio_dim(self) -> int:
        sizes = self._sizes()
        return sum(sizes[k] for k in self.proprio_keys)

    def proprio_slice(self, key: str) -> slice | None:
        """Columns of ``key`` in the proprioceptive vector; None when the policy does not observe it."""
        start, sizes = 0, self._sizes()
        for k in self.proprio_keys:
            if k == key:
                return slice(start, start + sizes[k])
            start += sizes[k]
        return None

    def proprio_columns(self, per_key: dict[str, float], default: float = 0.0) -> np.ndarray:
        """(P,) one value per proprioceptive column: ``per_key[key]`` on that key's columns, else ``default``."""
        out = np.full(self.proprio_dim, default, dtype=np.float64)
        for k, v in per_key.items():
            sl = self.proprio_slice(k)
            if sl is not None:
                out[sl] = v
        return out

    def to_dict(self) -> dict:
        return {"cameras": list(self.cameras), "proprio_keys": list(self.proprio_keys),
                "n_joints": int(self.n_joints), "image_hz": float(self.image_hz)}


def proprio_vector(keys: Sequence[str], tool_pos: np.ndarray, tool_quat: np.ndarray, joint_pos: np.ndarray,
                   force_est: np.ndarray) -> np.ndarray:
    """(N, P) proprioceptive features in the order of ``keys``."""
    parts = {"tool_pos": lambda: np.asarray(tool_pos, np.float64),
             "tool_rot6d": lambda: _rot6d(tool_quat),
             "joint_pos": lambda: np.asarray(joint_pos, np.float64),
             "force_est": lambda: np.asarray(force_est, np.float64).reshape(-1, 1)}
    return np.concatenate([parts[k]() for k in keys], axis=-1).astype(np.float32)


def action_vector(cfg: PolicyConfig, tool_pos: np.ndarray, tool_quat: np.ndarray, force: np.ndarray) -> np.ndarray:
    """(N, A) action targets [pos, rot6d, extras] (see module docstring)."""
    parts = [np.asarray(tool_pos, np.float64), _rot6d(tool_quat)]
    stiff, offset = acp_labels(force, tool_quat, cfg.acp)
    for c in cfg.extra_channels:
        parts.append({"force": np.asarray(force, np.float64).reshape(-1, 1), "stiffness": stiff[:, None],
                      "vt_offset": offset}[c])
    return np.concatenate(parts, axis=-1).astype(np.float32)


def _rot6d(q: np.ndarray) -> np.ndarray:
    r = quat_to_matrix(q)
    return np.concatenate([r[..., :, 0], r[..., :, 1]], axis=-1)


def resize_images(images: np.ndarray, size: tuple[int, int]) -> torch.Tensor:
    """(K, H, W, 3) uint8 -> (K, 3, h, w) uint8 tensor, bilinear (antialiased) resize when needed."""
    x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2)
    if tuple(x.shape[-2:]) == tuple(size):
        return x.contiguous()
    out = []
    for i in range(0, len(x), 256):
        y = F.interpolate(x[i:i + 256].float(), size=tuple(size), mode="bilinear", antialias=True, align_corners=False)
        out.append(y.round().clamp(0, 255).to(torch.uint8))
    return torch.cat(out).contiguous()


class SequenceDataset(torch.utils.data.Dataset):
    """Image-rate samples of the episodes ``episodes`` of a replay buffer (all in memory)."""

    def __init__(self, buffer: ReplayBuffer | str | Path, cfg: PolicyConfig, episodes: Sequence[int] | None = None):
        rb = buffer if isinstance(buffer, ReplayBuffer) else ReplayBuffer.open(buffer, "r")
        self.cfg = cfg
        cams = list(cfg.encoder.cameras)
        missing = [c for c in cams if c not in rb.camera_names]
        if missing:
            raise ConfigError(f"{rb.path}: cameras {missing} not in dataset (has {rb.camera_names})")
        eps = list(range(rb.n_episodes)) if episodes is None else list(episodes)
        if not eps:
            raise ConfigError(f"{rb.path}: no episodes selected")
        n_joints = int(rb.schema.low_dim["joint_pos"].shape[0])
        self.shape_meta = ShapeMeta(cams, list(cfg.encoder.proprio), n_joints, float(rb.attrs.get("image_hz", 10)))
        self.episodes = eps
        imgs: dict[str, list[torch.Tensor]] = {c: [] for c in cams}
        proprio, action, starts, ends = [], [], [], []
        offset = 0
        for e in eps:
            ep = rb.get_episode(e, cameras=cams)
            idx = ep.obs_index
            if len(idx) == 0:
                continue
            pos, quat = ep.low_dim["tool_pos"][idx], ep.low_dim["tool_quat"][idx]
            force = ep.low_dim["force_est"][idx]
            proprio.append(proprio_vector(cfg.encoder.proprio, pos, quat, ep.low_dim["joint_pos"][idx], force))
            action.append(action_vector(cfg, pos, quat, force))
            for c in cams:
                imgs[c].append(resize_images(ep.images[c], cfg.encoder.image_size))
            k = len(idx)
            starts.append(np.full(k, offset))
            ends.append(np.full(k, offset + k))
            offset += k
        if offset == 0:
            raise ConfigError(f"{rb.path}: selected episodes have no images")
        self.images = {c: torch.cat(v) for c, v in imgs.items()}
        self.proprio = torch.from_numpy(np.concatenate(proprio))
        self.action = torch.from_numpy(np.concatenate(action))
        self.ep_start = torch.from_numpy(np.concatenate(starts))
        self.ep_end = torch.from_numpy(np.concatenate(ends))
        self.fingerprint = rb.fingerprint()

    def __len__(self) -> int:
        return len(self.proprio)

    def sample_indices(self, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Padded (B, T_o) observation and (B, T_p) action image indices for sample indices (B,)."""
        idx = torch.as_tensor(idx, dtype=torch.long)
        to, tp = self.cfg.obs_horizon, self.cfg.pred_horizon
        obs = idx[:, None] + torch.arange(-to + 1, 1)[None, :]
        obs = torch.maximum(obs, self.ep_start[idx][:, None])
        act = idx[:, None] + torch.arange(1, tp + 1)[None, :]
        act = torch.minimum(act, self.ep_end[idx][:, None] - 1)
        return obs, act

    def get_batch(self, idx: Sequence[int] | torch.Tensor) -> dict:
        """Batch dict: ``images`` {cam: (B, T_o, 3, H, W) uint8}, ``proprio`` (B, T_o, P), ``action`` (B, T_p, A)."""
        obs, act = self.sample_indices(torch.as_tensor(idx, dtype=torch.long))
        return {"images": {c: v[obs] for c, v in self.images.items()},
                "proprio": self.proprio[obs], "action": self.action[act]}

    def __getitem__(self, i: int) -> dict:
        b = self.get_batch([int(i)])
        return {"images": {c: v[0] for c, v in b["images"].items()}, "proprio": b["proprio"][0], "action": b["action"][0]}

    def normalizer_data(self) -> dict[str, np.ndarray]:
        """Arrays the normaliser is fitted on (all image-rate samples)."""
        return {"proprio": self.proprio.numpy(), "action": self.action.numpy()}
