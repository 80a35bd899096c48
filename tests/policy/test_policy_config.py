import pytest

from scp_wbc.config import ConfigError
from scp_wbc.policy.config import apply_overrides, config_diff, config_from_dict, preset


def test_presets_are_valid_and_round_trip():
    for name in ("cpu", "paper"):
        cfg = preset(name)
        assert cfg.obs_horizon == 2 and cfg.pred_horizon == 16 and cfg.action_horizon == 8
        assert cfg.diffusion.train_steps == 100 and cfg.diffusion.inference_steps == 16
        assert cfg.denoiser.type == "unet1d"
        assert config_diff(cfg, config_from_dict(cfg.to_dict())) == []
    paper = preset("paper")
    assert paper.encoder.crop == (230, 230) and paper.encoder.width == 64 and len(paper.encoder.cameras) == 3
    assert paper.train.lr == 1e-4 and paper.train.weight_decay == 1e-6 and paper.train.batch_size == 64
    assert paper.diffusion.prediction_type == "epsilon" and paper.diffusion.clip_sample
    assert paper.diffusion.beta_schedule == "squaredcos_cap_v2"
    assert preset("cpu").action_dim == 3 + 6 + 1 + 1 + 3


def test_overrides_and_errors():
    cfg = apply_overrides(preset("cpu"), ["denoiser.type=transformer", "train.lr=3e-4", "extra_channels=[force]"])
    assert cfg.denoiser.type == "transformer" and cfg.train.lr == 3e-4 and cfg.action_dim == 10
    assert set(config_diff(preset("cpu"), cfg)) == {"denoiser.type", "train.lr", "extra_channels"}
    with pytest.raises(ConfigError, match="train.stepz"):
        apply_overrides(preset("cpu"), ["train.stepz=3"])
    with pytest.raises(ConfigError, match="denoiser.type"):
        apply_overrides(preset("cpu"), ["denoiser.type=mlp"])
    with pytest.raises(ConfigError, match="crop"):
        apply_overrides(preset("cpu"), ["encoder.crop=[200,200]"])
    with pytest.raises(ConfigError, match="key=value"):
        apply_overrides(preset("cpu"), ["train.steps"])
    with pytest.raises(ConfigError, match="unknown policy config"):
        preset("gpu")
    with pytest.raises(ConfigError, match="extra_channels"):
        apply_overrides(preset("cpu"), ["extra_channels=[torque]"])


def test_proprio_min_range_is_checked_against_the_observed_keys():
    cfg = apply_overrides(preset("cpu"), ["encoder.proprio_min_range={tool_rot6d: 0.5}"])
    assert cfg.encoder.proprio_min_range == {"tool_rot6d": 0.5}
    assert set(config_diff(preset("cpu"), cfg)) == {"encoder.proprio_min_range.tool_rot6d"}
    with pytest.raises(ConfigError, match="proprio_min_range.force_est.*not an observed key"):
        apply_overrides(preset("cpu"), ["encoder.proprio_min_range={force_est: 1.0}"])
    with pytest.raises(ConfigError, match="proprio_min_range.tool_pos"):
        apply_overrides(preset("cpu"), ["encoder.proprio_min_range={tool_pos: -0.1}"])
    with pytest.raises(ConfigError, match="proprio_min_range"):
        apply_overrides(preset("cpu"), ["encoder.proprio_min_range=[0.5]"])
