"""Synthetic demonstration datasets in the exact replay-buffer layout (for tests and benchmarks).

Each episode is a smooth wiping path on a horizontal plane at height ``plane_z`` (world m):
a boustrophedon-like Lissajous sweep whose centre and phase depend on the seed. The tool
points down (tool +z = world -z, i.e. against the plane normal) with a slowly varying yaw.
Images show a bright dot at the tool's position (``front``-like cameras) or a fixed marker
seen relative to the tool (the first camera, wrist-like), so the pose can be read from pixels.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from scp_wbc.data.replay_buffer import ReplayBuffer, demos_schema


def synthetic_episode(rng: np.random.Generator, *, duration: float = 6.0, low_dim_hz: int = 120,
                      image_hz: int = 10, camera_names: tuple[str, ...] = ("wrist", "front"),
                      image_size: tuple[int, int] = (96, 96), n_joints: int = 7,
                      plane_z: float = 0.2, force_ref: float = 10.0, amplitude: float = 1.0) -> dict[str, Any]:
    """One synthetic episode as keyword arguments for :meth:`ReplayBuffer.append_episode`.

    Args:
        rng: randomness for centre, phase, yaw and sensor noise.
        duration: episode length, s.
        low_dim_hz, image_hz: stream rates, Hz (``low_dim_hz`` must be a multiple of ``image_hz``).
        camera_names: cameras to render; the first one is rendered wrist-like.
        image_size: (height, width), px.
        n_joints: number of (fake) joint channels.
        plane_z: world height of the wiped plane, m.
        force_ref: mean normal force during contact, N.
        amplitude: scale of the sweep (1.0: about 0.24 m x 0.30 m).
    """
    if low_dim_hz % image_hz:
        raise ValueError(f"low_dim_hz {low_dim_hz} must be a multiple of image_hz {image_hz}")
    T = int(round(duration * low_dim_hz))
    t = np.arange(T) / low_dim_hz
    centre = np.array([0.55, 0.0]) + rng.uniform(-0.05, 0.05, 2)
    phase = rng.uniform(0.0, 2 * np.pi)
    s = t / duration
    x = centre[0] + amplitude * 0.12 * np.sin(2 * np.pi * 0.5 * s * 2 + phase) * (0.5 + 0.5 * s)
    y = centre[1] + amplitude * 0.15 * np.sin(2 * np.pi * 1.5 * s + phase / 2)
    z = np.full(T, plane_z)
    pos = np.stack([x, y, z], axis=1)
    yaw = 0.3 * np.sin(2 * np.pi * s + phase)
    quat = np.stack([np.zeros(T), np.cos(yaw / 2), np.sin(yaw / 2), np.zeros(T)], axis=1)
    k = np.arange(n_joints)[None, :]
    joint_pos = 0.3 * np.sin(k + 1.0 + 2.0 * x[:, None] * (k + 1)) + 0.4 * y[:, None] * np.cos(k)
    joint_vel = np.gradient(joint_pos, 1.0 / low_dim_hz, axis=0)
    joint_torque = 5.0 * np.cos(joint_pos) + rng.normal(0, 0.1, joint_pos.shape)
    ramp = np.clip(t / 0.5, 0.0, 1.0)
    force_gt = force_ref * ramp * (1.0 + 0.2 * np.sin(2 * np.pi * 2.0 * s + phase))
    force_est = force_gt + rng.normal(0, 0.3, T)
    in_contact = force_gt > 0.5
    step = low_dim_hz // image_hz
    obs_index = np.arange(0, T, step, dtype=np.int64)
    images = {name: _render(pos[obs_index], yaw[obs_index], image_size, wrist=(i == 0))
              for i, name in enumerate(camera_names)}
    low_dim = {
        "tool_pos": pos.astype(np.float32),
        "tool_quat": quat.astype(np.float32),
        "joint_pos": joint_pos.astype(np.float32),
        "joint_vel": joint_vel.astype(np.float32),
        "joint_torque": joint_torque.astype(np.float32),
        "force_est": force_est.astype(np.float32),
        "force_gt": force_gt.astype(np.float32),
        "in_contact": in_contact,
        "time": t,
    }
    return {"low_dim": low_dim, "images": images, "obs_time": t[obs_index], "obs_index": obs_index}


def _render(pos: np.ndarray, yaw: np.ndarray, size: tuple[int, int], wrist: bool) -> np.ndarray:
    """(K, H, W, 3) uint8 images with a Gaussian dot; pixel coordinates follow the tool."""
    h, w = size
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    out = np.empty((len(pos), h, w, 3), dtype=np.uint8)
    for i, (p, a) in enumerate(zip(pos, yaw)):
        if wrist:  # a fixed marker at (0.55, 0) seen from the tool, rotated by yaw
            d = np.array([0.55 - p[0], 0.0 - p[1]])
            c, s = np.cos(-a), np.sin(-a)
            d = np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])
            u, v = w / 2 + d[1] * w * 2.0, h / 2 + d[0] * h * 2.0
        else:
            u, v = w / 2 + (p[1] / 0.4) * w, h / 2 + ((p[0] - 0.55) / 0.4) * h
        sigma = 0.04 * w
        blob = np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * sigma**2))
        img = np.empty((h, w, 3), dtype=np.float32)
        img[..., 0] = 40 + 200 * blob
        img[..., 1] = 60 + 150 * blob * (0.5 + 0.5 * np.cos(a * 3))
        img[..., 2] = 90 + 100 * (1 - blob)
        out[i] = np.clip(img, 0, 255).astype(np.uint8)
    return out


def write_synthetic_dataset(path: str | Path, n_episodes: int = 4, seed: int = 0, *,
                            camera_names: tuple[str, ...] = ("wrist", "front"),
                            image_size: tuple[int, int] = (96, 96), n_joints: int = 7,
                            duration: float = 6.0, low_dim_hz: int = 120, image_hz: int = 10,
                            amplitude: float = 1.0, overwrite: bool = True) -> ReplayBuffer:
    """Write ``n_episodes`` synthetic episodes to a new buffer at ``path`` and return it (mode "a")."""
    rng = np.random.default_rng(seed)
    attrs = {"task": "synthetic", "robot": "synthetic", "camera_names": list(camera_names),
             "image_size": list(image_size), "low_dim_hz": low_dim_hz, "image_hz": image_hz}
    rb = ReplayBuffer.create(path, attrs, demos_schema(n_joints, camera_names, image_size), overwrite=overwrite)
    for e in range(n_episodes):
        ep = synthetic_episode(rng, duration=duration, low_dim_hz=low_dim_hz, image_hz=image_hz,
                               camera_names=camera_names, image_size=image_size, n_joints=n_joints,
                               amplitude=amplitude)
        rb.append_episode(**ep, meta={"seed": seed * 1000 + e, "success": True, "wipe_count": 1})
    return rb
