"""Policy configuration: dataclasses loaded strictly, plus the ``cpu`` and ``paper`` presets.

``paper`` follows Section IV of the paper (T_o=2, T_a=8, T_p=16, 230x230 random crops, 1-D conv
U-Net denoiser, batch 64, AdamW lr 1e-4 / wd 1e-6 with cosine decay, 100 DDPM train steps,
16 DDIM inference steps) with a full-width GroupNorm ResNet-18 per camera. ``cpu`` keeps the
algorithm and shrinks images, encoder width and U-Net channels so that it trains on two CPU cores.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from scp_wbc.config import ConfigError, check_range, from_dict, to_dict
from scp_wbc.config import apply_overrides as _apply

EXTRA_CHANNELS = ("force", "stiffness", "vt_offset")
#: Width of each extra action channel.
EXTRA_DIMS = {"force": 1, "stiffness": 1, "vt_offset": 3}
PROPRIO_KEYS = ("tool_pos", "tool_rot6d", "joint_pos", "force_est")


@dataclass
class EncoderConfig:
    """Image and proprioception encoders.

    ``cameras``: camera names to use (each must exist in the dataset);
    ``image_size``: (h, w) px images are resized to (if they differ) before cropping;
    ``crop``: (h, w) px random crop at training, centre crop at inference;
    ``width``: channels of the first ResNet-18 stage (64 = standard ResNet-18).
    ``proprio_min_range``: per observed proprioceptive key, the narrowest range (max - min, in the
    key's units: m, 6-D rotation entries, rad, N) its normaliser gives each column; a column the
    demonstrations span more narrowly is widened about its centre. On a flat surface the tool
    axis barely turns, so without it a 2 deg tilt moves a normalised 6-D entry by up to 0.95 (on
    the [-1, 1] scale); ``{tool_rot6d: 0.5}`` bounds that at 0.14. Empty (off) by default.
    """

    cameras: list[str] = field(default_factory=lambda: ["wrist", "side"])
    image_size: tuple[int, int] = (96, 96)
    crop: tuple[int, int] = (84, 84)
    width: int = 16
    pooling: Literal["spatial_softmax", "avg"] = "spatial_softmax"
    num_keypoints: int = 32
    feature_dim: int = 64
    share_encoder: bool = False
    proprio: list[str] = field(default_factory=lambda: ["tool_pos", "tool_rot6d", "joint_pos"])
    proprio_hidden: int = 128
    proprio_dim: int = 64
    proprio_min_range: dict[str, float] = field(default_factory=dict)  # see the class docstring

    def validate(self, source: str) -> None:
        for i, (c, s) in enumerate(zip(self.crop, self.image_size)):
            if not 8 <= c <= s:
                raise ConfigError(f"{source}: key 'encoder.crop[{i}]': {c} must be in [8, image_size {s}]")
        check_range(source, "encoder.width", self.width, 4, 512)
        if self.width % 4:
            raise ConfigError(f"{source}: key 'encoder.width': {self.width} must be a multiple of 4 (GroupNorm)")
        check_range(source, "encoder.num_keypoints", self.num_keypoints, 1, 1024)
        check_range(source, "encoder.feature_dim", self.feature_dim, 1, 4096)
        bad = [p for p in self.proprio if p not in PROPRIO_KEYS]
        if bad:
            raise ConfigError(f"{source}: key 'encoder.proprio': unknown {bad}; expected a subset of {list(PROPRIO_KEYS)}")
        for k, v in self.proprio_min_range.items():
            if k not in self.proprio:
                raise ConfigError(f"{source}: key 'encoder.proprio_min_range.{k}': not an observed key; "
                                  f"expected one of {list(self.proprio)}")
            check_range(source, f"encoder.proprio_min_range.{k}", v, 0.0, 1e3)


@dataclass
class DenoiserConfig:
    """Noise-prediction network: ``unet1d`` (FiLM-conditioned temporal U-Net) or ``transformer``."""

    type: Literal["unet1d", "transformer"] = "unet1d"
    step_embed_dim: int = 64
    down_dims: list[int] = field(default_factory=lambda: [64, 128])
    kernel_size: int = 5
    n_groups: int = 8
    n_layer: int = 4
    n_head: int = 4
    n_emb: int = 128
    p_drop: float = 0.0

    def validate(self, source: str) -> None:
        if not self.down_dims:
            raise ConfigError(f"{source}: key 'denoiser.down_dims': must not be empty")
        for i, d in enumerate(self.down_dims):
            if d % self.n_groups:
                raise ConfigError(f"{source}: key 'denoiser.down_dims[{i}]': {d} not divisible by n_groups {self.n_groups}")
        if self.n_emb % self.n_head:
            raise ConfigError(f"{source}: key 'denoiser.n_emb': {self.n_emb} not divisible by n_head {self.n_head}")
        check_range(source, "denoiser.p_drop", self.p_drop, 0.0, 0.9)
        if self.kernel_size % 2 == 0:
            raise ConfigError(f"{source}: key 'denoiser.kernel_size': must be odd, got {self.kernel_size}")


@dataclass
class DiffusionConfig:
    """Schedulers (diffusers): DDPM for training, DDIM for inference."""

    train_steps: int = 100
    inference_steps: int = 16
    beta_schedule: str = "squaredcos_cap_v2"
    prediction_type: Literal["epsilon", "sample"] = "epsilon"
    clip_sample: bool = True

    def validate(self, source: str) -> None:
        check_range(source, "diffusion.train_steps", self.train_steps, 2, 10000)
        check_range(source, "diffusion.inference_steps", self.inference_steps, 1, self.train_steps)


@dataclass
class AcpLabelConfig:
    """ACP labels (Hou et al.): stiffness k from k_max at f <= f_low to k_min at f >= f_high (N/m, N);
    virtual-target offset = (f / k) along the tool +z axis (into the surface), world m."""

    k_max: float = 1000.0
    k_min: float = 200.0
    f_low: float = 2.0
    f_high: float = 15.0

    def validate(self, source: str) -> None:
        check_range(source, "acp.k_min", self.k_min, 1e-3, None)
        check_range(source, "acp.k_max", self.k_max, self.k_min, None)
        check_range(source, "acp.f_high", self.f_high, self.f_low + 1e-6, None)


@dataclass
class TrainConfig:
    """Optimisation (paper: AdamW lr 1e-4, wd 1e-6, cosine with warm-up, batch 64) and bookkeeping.

    ``proprio_noise``: std of Gaussian noise added, independently per observation step and
    dimension, to the normalised proprioception (range [-1, 1]) of each training sample; 0 = off.
    It blurs the motion the two observed poses encode more than where the tool is, so the policy
    leans more on its cameras. Validation and inference see the proprioception as it is.

    ``tilt_noise_deg``: std (deg, per world axis) of a random rotation that turns the observed
    tool orientation (``tool_rot6d``, before normalisation) of each training sample, the same
    rotation at every observation step; the action targets are left as demonstrated. Where the
    demonstrations hardly vary in orientation (a flat board), the normaliser stretches that
    variation over [-1, 1], and a tool tilted by a few degrees (a moved surface, re-registration)
    is then far outside everything the policy saw; this teaches it to predict the same motion.
    0 = off; a policy without ``tool_rot6d`` in its proprioception ignores it.
    """

    steps: int = 2000
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 1e-6
    warmup_steps: int = 100
    lr_schedule: str = "cosine"
    ema_power: float = 0.75
    ema_max_decay: float = 0.9999
    ema_update_after_step: int = 0
    val_fraction: float = 0.1
    val_every: int = 200
    val_batches: int = 2
    ckpt_every: int = 500
    grad_clip: float = 0.0
    proprio_noise: float = 0.0  # see the class docstring
    tilt_noise_deg: float = 0.0  # see the class docstring

    def validate(self, source: str) -> None:
        check_range(source, "train.steps", self.steps, 1, None)
        check_range(source, "train.batch_size", self.batch_size, 1, None)
        check_range(source, "train.lr", self.lr, 0.0, 1.0)
        check_range(source, "train.val_fraction", self.val_fraction, 0.0, 0.9)
        check_range(source, "train.ema_max_decay", self.ema_max_decay, 0.0, 1.0)
        check_range(source, "train.proprio_noise", self.proprio_noise, 0.0, 1.0)
        check_range(source, "train.tilt_noise_deg", self.tilt_noise_deg, 0.0, 30.0)


@dataclass
class PolicyConfig:
    """Full diffusion-policy configuration; ``name`` is the preset it came from."""

    name: str = "cpu"
    obs_horizon: int = 2
    pred_horizon: int = 16
    action_horizon: int = 8
    extra_channels: list[str] = field(default_factory=lambda: list(EXTRA_CHANNELS))
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    denoiser: DenoiserConfig = field(default_factory=DenoiserConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    acp: AcpLabelConfig = field(default_factory=AcpLabelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def validate(self, source: str) -> None:
        check_range(source, "obs_horizon", self.obs_horizon, 1, 16)
        check_range(source, "pred_horizon", self.pred_horizon, 1, 256)
        check_range(source, "action_horizon", self.action_horizon, 1, self.pred_horizon)
        bad = [c for c in self.extra_channels if c not in EXTRA_CHANNELS]
        if bad or len(set(self.extra_channels)) != len(self.extra_channels):
            raise ConfigError(f"{source}: key 'extra_channels': expected distinct values of {list(EXTRA_CHANNELS)}, got {self.extra_channels}")
        if self.denoiser.type == "unet1d":
            n_down = len(self.denoiser.down_dims) - 1
            if self.pred_horizon % (2 ** n_down):
                raise ConfigError(f"{source}: key 'pred_horizon': {self.pred_horizon} must be divisible by "
                                  f"2**{n_down} for a U-Net with {len(self.denoiser.down_dims)} levels")

    @property
    def action_dim(self) -> int:
        """Position (3) + 6-D rotation (6) + extra channels."""
        return 9 + sum(EXTRA_DIMS[c] for c in self.extra_channels)

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)


def cpu_config() -> PolicyConfig:
    """Small preset for CPU training (2 cameras, 84x84 crops from 96x96, ResNet-18 width 16,
    two-level U-Net 64-128).

    Its cameras are ``wrist`` and ``side``: of the two fixed cameras, ``side`` sees more of the
    surface past the arm over the demonstrations (89-90 % on average against 71-83 % for
    ``front``, which looks over the robot's shoulder; ``scp-wbc tasks check T --demos D``), and
    policies trained with it did better in closed loop on the whiteboard and the windscreen.
    On the free-form surface the ``front`` camera did better (``encoder.cameras=[wrist, front]``).

    Its short schedule (2000 steps) uses lr 1e-3 and predicts the clean action sequence
    (``prediction_type: sample``): with a few hundred CPU steps, epsilon prediction had not yet
    learnt the observation conditioning (open-loop error above the hold-position baseline on
    whiteboard demonstrations) while sample prediction had. ``paper`` keeps epsilon / 1e-4.
    """
    return PolicyConfig(name="cpu", diffusion=DiffusionConfig(prediction_type="sample"), train=TrainConfig(lr=1e-3))


def paper_config() -> PolicyConfig:
    """Paper-sized preset (3 cameras, 230x230 crops from 240x240, full-width ResNet-18, U-Net)."""
    return PolicyConfig(
        name="paper",
        diffusion=DiffusionConfig(prediction_type="epsilon"),
        encoder=EncoderConfig(cameras=["wrist", "front", "side"], image_size=(240, 240), crop=(230, 230), width=64, feature_dim=64,
                              proprio_hidden=256, proprio_dim=64),
        denoiser=DenoiserConfig(step_embed_dim=128, down_dims=[256, 512, 1024], n_emb=256, n_head=4, n_layer=8),
        train=TrainConfig(steps=100_000, lr=1e-4, warmup_steps=500, val_every=2000, ckpt_every=5000, val_batches=4),
    )


PRESETS = {"cpu": cpu_config, "paper": paper_config}


def preset(name: str) -> PolicyConfig:
    """A fresh copy of preset ``name`` (``cpu`` or ``paper``)."""
    if name not in PRESETS:
        raise ConfigError(f"unknown policy config {name!r}; expected one of {sorted(PRESETS)}")
    return PRESETS[name]()


def config_from_dict(data: dict[str, Any], source: str = "policy config") -> PolicyConfig:
    """Strictly build a :class:`PolicyConfig` from a plain mapping (e.g. from a checkpoint)."""
    return from_dict(PolicyConfig, data, source)


def apply_overrides(cfg: PolicyConfig, overrides: list[str], source: str = "--override") -> PolicyConfig:
    """Return a copy of ``cfg`` with ``key.path=value`` overrides applied (values parsed as YAML).

    Raises:
        ConfigError: malformed override, unknown key, or a value of the wrong type / range.
    """
    return _apply(cfg, overrides, source)


def config_diff(a: PolicyConfig, b: PolicyConfig) -> list[str]:
    """Dotted keys whose values differ between two configs."""
    out: list[str] = []

    def walk(x: Any, y: Any, prefix: str) -> None:
        if isinstance(x, dict) and isinstance(y, dict):
            for k in sorted(set(x) | set(y)):
                walk(x.get(k), y.get(k), f"{prefix}.{k}" if prefix else k)
        elif x != y:
            out.append(prefix)

    walk(to_dict(a), to_dict(b), "")
    return out


__all__ = ["PolicyConfig", "EncoderConfig", "DenoiserConfig", "DiffusionConfig", "AcpLabelConfig",
           "TrainConfig", "cpu_config", "paper_config", "preset", "apply_overrides", "config_from_dict",
           "config_diff", "EXTRA_CHANNELS", "EXTRA_DIMS"]
