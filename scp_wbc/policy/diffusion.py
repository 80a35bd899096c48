"""Visuomotor diffusion policy (paper Section II-C): DDPM training, DDIM inference over T_p poses.

Observations (T_o steps of camera images and proprioception) are encoded into one feature
vector per step (GroupNorm ResNet-18 per camera + proprio MLP). The denoiser predicts the noise
added to the normalised action sequence; at inference an action sequence is drawn from
N(0, I) (seeded) and denoised with DDIM, then unnormalised and converted to positions and unit
quaternions.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from diffusers import DDIMScheduler, DDPMScheduler
from torch import nn

from scp_wbc import numerics
from scp_wbc import quaternion as qt
from scp_wbc.config import ConfigError, check_range
from scp_wbc.policy.config import EXTRA_DIMS, PolicyConfig
from scp_wbc.policy.dataset import ShapeMeta, proprio_vector, resize_images
from scp_wbc.policy.encoders import ProprioMLP, ResNet18GN, center_crop, random_crop
from scp_wbc.policy.intents import Intents, Observation, PolicyInputError, PolicyOutputError
from scp_wbc.policy.normalizer import LinearNormalizer
from scp_wbc.policy.rotation import make_sign_consistent, rot6d_to_quat
from scp_wbc.policy.transformer_denoiser import TransformerDenoiser
from scp_wbc.policy.unet1d import ConditionalUnet1D

numerics.configure_torch(torch)  # portable numerics: no oneDNN convolutions


def rotvec_to_matrix(rotvec: torch.Tensor) -> torch.Tensor:
    """(B, 3) rotation vectors (rad) -> (B, 3, 3) rotation matrices of the same dtype
    (:mod:`scp_wbc.quaternion`)."""
    r = rotvec.detach().cpu().double().numpy()
    return torch.from_numpy(qt.quat_to_matrix(qt.quat_from_rotvec(r))).to(rotvec.dtype)


def tilt_rot6d(proprio: torch.Tensor, rotation: torch.Tensor, cols: slice | None) -> torch.Tensor:
    """Raw proprioception (B, T_o, P) with its 6-D tool rotation (columns ``cols``: the first two
    columns of the world-frame rotation matrix) turned by ``rotation`` (B, 3, 3), R -> rotation R;
    unchanged when ``cols`` is None (no orientation observed)."""
    if cols is None:
        return proprio
    b, to = proprio.shape[:2]
    d6 = proprio[..., cols].reshape(b, to, 2, 3)
    turned = torch.einsum("bij,btkj->btki", rotation, d6).reshape(b, to, 6)
    out = proprio.clone()
    out[..., cols] = turned
    return out


class DiffusionPolicy(nn.Module):
    """Diffusion policy network with its normaliser and schedulers."""

    def __init__(self, cfg: PolicyConfig, shape_meta: ShapeMeta):
        super().__init__()
        self.cfg = cfg
        self.shape_meta = shape_meta
        enc = cfg.encoder
        self.normalizer = LinearNormalizer({"proprio": shape_meta.proprio_dim, "action": cfg.action_dim})

        def make_cnn() -> ResNet18GN:
            return ResNet18GN(enc.width, enc.feature_dim, enc.pooling, enc.num_keypoints)

        if enc.share_encoder:
            shared = make_cnn()
            self.image_encoders = nn.ModuleDict({c: shared for c in shape_meta.cameras})
        else:
            self.image_encoders = nn.ModuleDict({c: make_cnn() for c in shape_meta.cameras})
        self.proprio_encoder = ProprioMLP(shape_meta.proprio_dim, enc.proprio_hidden, enc.proprio_dim)
        self.obs_dim = enc.feature_dim * len(shape_meta.cameras) + enc.proprio_dim
        d = cfg.denoiser
        if d.type == "unet1d":
            self.denoiser = ConditionalUnet1D(cfg.action_dim, self.obs_dim * cfg.obs_horizon, d.step_embed_dim,
                                              d.down_dims, d.kernel_size, d.n_groups)
        else:
            self.denoiser = TransformerDenoiser(cfg.action_dim, self.obs_dim, cfg.pred_horizon, cfg.obs_horizon,
                                                d.n_emb, d.n_head, d.n_layer, d.p_drop)
        s = cfg.diffusion
        common = dict(num_train_timesteps=s.train_steps, beta_schedule=s.beta_schedule,
                      clip_sample=s.clip_sample, prediction_type=s.prediction_type)
        self.train_scheduler = DDPMScheduler(**common)
        self.infer_scheduler = DDIMScheduler(**common, set_alpha_to_one=True, steps_offset=0)
        self.infer_scheduler.set_timesteps(s.inference_steps)

    def set_inference_steps(self, steps: int) -> None:
        """Run DDIM with ``steps`` denoising steps from now on (1 .. ``diffusion.train_steps``).

        More steps cost inference time in proportion and follow the trained DDPM chain more
        closely; the network is the same. ``cfg.diffusion.inference_steps`` is updated with it.

        Raises:
            ConfigError: ``steps`` not a whole number in that range (nothing is changed).
        """
        if isinstance(steps, bool) or int(steps) != steps:
            raise ConfigError(f"inference steps: key 'diffusion.inference_steps': {steps!r} is not a whole number")
        check_range("inference steps", "diffusion.inference_steps", steps, 1, self.cfg.diffusion.train_steps)
        self.cfg.diffusion.inference_steps = int(steps)
        self.infer_scheduler.set_timesteps(int(steps))

    # ------------------------------------------------------------------ encoding
    def encode_obs(self, images: dict[str, torch.Tensor], proprio: torch.Tensor,
                   crop_offsets: dict[str, torch.Tensor] | None = None,
                   proprio_noise: torch.Tensor | None = None,
                   proprio_tilt: torch.Tensor | None = None) -> torch.Tensor:
        """Features (B, T_o, obs_dim) from images {cam: (B, T_o, 3, H, W) uint8} and raw proprio (B, T_o, P).

        ``crop_offsets`` {cam: (B*T_o, 2)} gives random-crop corners (training); None -> centre crop.
        ``proprio_noise`` (B, T_o, P) is added to the normalised proprioception (training).
        ``proprio_tilt`` (B, 3, 3) world-frame rotations turn the observed tool orientation of each
        sample, at every step, before normalisation (training).
        """
        b, to = proprio.shape[:2]
        feats = []
        crop = tuple(self.cfg.encoder.crop)
        for cam in self.shape_meta.cameras:
            x = images[cam].reshape(b * to, *images[cam].shape[2:])
            x = random_crop(x, crop, crop_offsets[cam]) if crop_offsets is not None else center_crop(x, crop)
            x = x.float() * (2.0 / 255.0) - 1.0
            feats.append(self.image_encoders[cam](x).reshape(b, to, -1))
        if proprio_tilt is not None:
            proprio = tilt_rot6d(proprio, proprio_tilt.to(proprio), self.shape_meta.proprio_slice("tool_rot6d"))
        prop = self.normalizer.normalize("proprio", proprio)
        if proprio_noise is not None:
            prop = prop + proprio_noise.to(prop)
        feats.append(self.proprio_encoder(prop))
        return torch.cat(feats, dim=-1)

    def _denoise(self, sample: torch.Tensor, t: torch.Tensor, obs_feat: torch.Tensor) -> torch.Tensor:
        if self.cfg.denoiser.type == "unet1d":
            return self.denoiser(sample, t, obs_feat.flatten(1))
        return self.denoiser(sample, t, obs_feat)

    # ------------------------------------------------------------------ training
    def training_randomness(self, batch_size: int, generator: torch.Generator,
                            augment_proprio: bool = True) -> dict[str, Any]:
        """Noise (B, T_p, A), diffusion steps (B,), crop corners {cam: (B*T_o, 2)} and, with
        ``train.proprio_noise`` and ``augment_proprio``, proprioception noise (B, T_o, P), and with
        ``train.tilt_noise_deg``, one tool-orientation tilt (B, 3, 3) per sample, from ``generator``
        (drawn last, in that order, so the other draws do not depend on them)."""
        cfg = self.cfg
        noise = torch.randn(batch_size, cfg.pred_horizon, cfg.action_dim, generator=generator)
        steps = torch.randint(0, cfg.diffusion.train_steps, (batch_size,), generator=generator)
        h, w = cfg.encoder.image_size
        ch, cw = cfg.encoder.crop
        crops = {}
        for cam in self.shape_meta.cameras:
            r = torch.randint(0, h - ch + 1, (batch_size, cfg.obs_horizon, 1), generator=generator)
            c = torch.randint(0, w - cw + 1, (batch_size, cfg.obs_horizon, 1), generator=generator)
            crops[cam] = torch.cat([r, c], dim=-1)
        out = {"noise": noise, "timesteps": steps, "crops": crops}
        if augment_proprio and cfg.train.proprio_noise > 0.0:
            shape = (batch_size, cfg.obs_horizon, self.shape_meta.proprio_dim)
            out["proprio_noise"] = cfg.train.proprio_noise * torch.randn(shape, generator=generator)
        if augment_proprio and cfg.train.tilt_noise_deg > 0.0:
            rotvec = np.deg2rad(cfg.train.tilt_noise_deg) * torch.randn(batch_size, 3, generator=generator)
            out["proprio_tilt"] = rotvec_to_matrix(rotvec)
        return out

    def compute_loss(self, batch: dict, randomness: dict[str, Any]) -> torch.Tensor:
        """Mean squared error between the added noise and the predicted noise (Eq. ddpm-loss)."""
        dev = self.normalizer.action_scale.device
        action = self.normalizer.normalize("action", batch["action"].to(dev))
        noise = randomness["noise"].to(dev)
        t = randomness["timesteps"].to(dev)
        crops = {c: v.reshape(-1, 2).to(dev) for c, v in randomness["crops"].items()}
        images = {c: v.to(dev) for c, v in batch["images"].items()}
        obs = self.encode_obs(images, batch["proprio"].to(dev), crops, randomness.get("proprio_noise"),
                              randomness.get("proprio_tilt"))
        noisy = self.train_scheduler.add_noise(action, noise, t)
        pred = self._denoise(noisy, t, obs)
        target = noise if self.cfg.diffusion.prediction_type == "epsilon" else action
        return F.mse_loss(pred, target)

    def forward(self, batch: dict, randomness: dict[str, Any]) -> torch.Tensor:
        """Training loss (so that DistributedDataParallel hooks into the gradient computation)."""
        return self.compute_loss(batch, randomness)

    # ------------------------------------------------------------------ sampling
    def sample_actions(self, images: dict[str, torch.Tensor], proprio: torch.Tensor,
                       generator: torch.Generator | None = None) -> torch.Tensor:
        """Raw (unnormalised) action sequences (B, T_p, A) by DDIM from observation tensors."""
        dev = self.normalizer.action_scale.device
        obs = self.encode_obs({c: v.to(dev) for c, v in images.items()}, proprio.to(dev))
        b = proprio.shape[0]
        x = torch.randn(b, self.cfg.pred_horizon, self.cfg.action_dim, generator=generator).to(dev)
        sched = self.infer_scheduler
        for t in sched.timesteps:
            tt = torch.full((b,), int(t), device=dev, dtype=torch.long)
            eps = self._denoise(x, tt, obs)
            x = sched.step(eps, t, x).prev_sample
        return self.normalizer.unnormalize("action", x)

    def predict(self, obs_history: Sequence[Observation] | dict[str, Any], seed: int | None = None) -> Intents:
        """Predict the next T_p tool poses from the latest T_o observations.

        Args:
            obs_history: a list of :class:`Observation` (oldest first), or a dict with ``images``
                {cam: (T, H, W, 3) uint8}, ``tool_pos`` (T, 3), ``tool_quat`` (T, 4) wxyz,
                ``joint_pos`` (T, n) and optionally ``force_est`` (T,). The last T_o steps are used;
                a shorter history is padded by repeating its first step.
            seed: seed of the initial noise (None: nondeterministic).

        Raises:
            PolicyInputError: malformed history. PolicyOutputError: non-finite prediction.
        """
        t0 = time.perf_counter()
        images, proprio, last_quat = self._prepare(obs_history)
        gen = torch.Generator().manual_seed(int(seed)) if seed is not None else None
        was_training = self.training
        self.eval()
        try:
            with torch.inference_mode():
                act = self.sample_actions(images, proprio, gen)[0].cpu().double().numpy()
        finally:
            self.train(was_training)
        if not np.all(np.isfinite(act)):
            raise PolicyOutputError("policy produced non-finite actions (check the checkpoint and inputs)")
        try:
            quats = make_sign_consistent(rot6d_to_quat(act[:, 3:9]), last_quat)
        except ValueError as exc:
            raise PolicyOutputError(f"policy produced a degenerate rotation: {exc}") from exc
        extras, col = {}, 9
        for c in self.cfg.extra_channels:
            n = EXTRA_DIMS[c]
            extras[c] = act[:, col:col + n] if n > 1 else act[:, col]
            col += n
        return Intents(positions=act[:, :3].copy(), quats=quats, dt=1.0 / self.shape_meta.image_hz,
                       action_horizon=self.cfg.action_horizon, latency_ms=(time.perf_counter() - t0) * 1e3,
                       force=extras.get("force"), stiffness=extras.get("stiffness"),
                       vt_offset=extras.get("vt_offset"), extras=extras)

    def _prepare(self, hist: Sequence[Observation] | dict[str, Any]) -> tuple[dict, torch.Tensor, np.ndarray]:
        sm = self.shape_meta
        if isinstance(hist, dict):
            d = hist
        else:
            hist = list(hist)
            if not hist:
                raise PolicyInputError("empty observation history")
            cams = hist[-1].images.keys()
            d = {"images": {c: np.stack([o.images[c] for o in hist if c in o.images]) for c in cams},
                 "tool_pos": np.stack([o.tool_pos for o in hist]),
                 "tool_quat": np.stack([o.tool_quat for o in hist]),
                 "joint_pos": np.stack([o.joint_pos for o in hist]),
                 "force_est": np.array([o.force_est for o in hist], dtype=np.float64)}
        try:
            pos = np.asarray(d["tool_pos"], np.float64).reshape(-1, 3)
            quat = np.asarray(d["tool_quat"], np.float64).reshape(-1, 4)
            q = np.asarray(d["joint_pos"], np.float64).reshape(len(pos), -1)
            force = np.asarray(d.get("force_est", np.zeros(len(pos))), np.float64).reshape(-1)
        except (KeyError, ValueError) as exc:
            raise PolicyInputError(f"malformed observation history: {exc}") from exc
        if q.shape[1] != sm.n_joints or len(quat) != len(pos) or len(force) != len(pos):
            raise PolicyInputError(f"observation history: expected {sm.n_joints} joints and equal lengths, "
                                   f"got tool_pos {pos.shape}, tool_quat {quat.shape}, joint_pos {q.shape}")
        for name, a in (("tool_pos", pos), ("tool_quat", quat), ("joint_pos", q), ("force_est", force)):
            if not np.all(np.isfinite(a)):
                raise PolicyInputError(f"observation history: non-finite {name}")
        to = self.cfg.obs_horizon
        sel = np.maximum(np.arange(len(pos) - to, len(pos)), 0)
        prop = proprio_vector(sm.proprio_keys, pos[sel], quat[sel], q[sel], force[sel])
        images = {}
        for c in sm.cameras:
            if c not in d["images"]:
                raise PolicyInputError(f"observation history: camera {c!r} missing (have {sorted(d['images'])})")
            im = np.asarray(d["images"][c])
            if im.ndim != 4 or im.shape[-1] != 3 or im.dtype != np.uint8 or len(im) < 1:
                raise PolicyInputError(f"observation history: camera {c!r} expects (T, H, W, 3) uint8, got "
                                       f"{im.shape} {im.dtype}")
            im_sel = np.maximum(np.arange(len(im) - to, len(im)), 0)
            images[c] = resize_images(im[im_sel], self.cfg.encoder.image_size)[None]
        return images, torch.from_numpy(prop)[None], quat[-1]

    def num_parameters(self) -> int:
        return sum(p.numel() for p in {id(p): p for p in self.parameters()}.values())
