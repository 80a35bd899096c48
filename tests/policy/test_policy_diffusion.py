import numpy as np
import pytest
import torch

from scp_wbc.data import ReplayBuffer
from scp_wbc.policy.dataset import SequenceDataset
from scp_wbc.policy.diffusion import DiffusionPolicy
from scp_wbc.policy.intents import Observation, PolicyInputError, PolicyOutputError


def _policy(tiny_data, cfg, seed=0):
    ds = SequenceDataset(tiny_data, cfg)
    torch.manual_seed(seed)
    pol = DiffusionPolicy(cfg, ds.shape_meta)
    pol.normalizer.fit(ds.normalizer_data())
    return pol, ds


def _history(tiny_data, k=5):
    ep = ReplayBuffer.open(tiny_data).get_episode(0)
    idx = ep.obs_index[k - 1:k + 1]
    return [Observation(images={c: ep.images[c][k - 1 + j] for c in ep.images},
                        tool_pos=ep.low_dim["tool_pos"][i], tool_quat=ep.low_dim["tool_quat"][i],
                        joint_pos=ep.low_dim["joint_pos"][i], force_est=float(ep.low_dim["force_est"][i]))
            for j, i in enumerate(idx)]


@pytest.mark.parametrize("denoiser", ["unet1d", "transformer"])
def test_loss_and_predict_shapes(tiny_data, tiny_config, denoiser):
    cfg = tiny_config(f"denoiser.type={denoiser}")
    pol, ds = _policy(tiny_data, cfg)
    gen = torch.Generator().manual_seed(0)
    loss = pol.compute_loss(ds.get_batch(torch.arange(8)), pol.training_randomness(8, gen))
    assert loss.ndim == 0 and torch.isfinite(loss) and loss > 0
    loss.backward()
    assert all(p.grad is not None for p in pol.denoiser.parameters())
    it = pol.predict(_history(tiny_data), seed=3)
    assert it.positions.shape == (16, 3) and it.quats.shape == (16, 4)
    np.testing.assert_allclose(np.linalg.norm(it.quats, axis=1), 1.0, atol=1e-9)
    assert it.force.shape == (16,) and it.stiffness.shape == (16,) and it.vt_offset.shape == (16, 3)
    assert it.action_horizon == 8 and it.dt == pytest.approx(0.1) and it.latency_ms > 0
    assert it.poses.shape == (16, 4, 4)
    again = pol.predict(_history(tiny_data), seed=3)
    np.testing.assert_array_equal(it.positions, again.positions)
    other = pol.predict(_history(tiny_data), seed=4)
    assert not np.allclose(it.positions, other.positions)


def test_predict_accepts_dict_and_short_history(tiny_data, tiny_config):
    cfg = tiny_config()
    pol, _ = _policy(tiny_data, cfg)
    hist = _history(tiny_data)
    d = {"images": {c: np.stack([o.images[c] for o in hist]) for c in hist[0].images},
         "tool_pos": np.stack([o.tool_pos for o in hist]), "tool_quat": np.stack([o.tool_quat for o in hist]),
         "joint_pos": np.stack([o.joint_pos for o in hist]), "force_est": np.array([o.force_est for o in hist])}
    np.testing.assert_array_equal(pol.predict(d, seed=1).positions, pol.predict(hist, seed=1).positions)
    # a single observation is padded to T_o = 2 by repetition
    one = pol.predict(hist[-1:], seed=1)
    two = pol.predict([hist[-1], hist[-1]], seed=1)
    np.testing.assert_array_equal(one.positions, two.positions)


def test_non_finite_detection(tiny_data, tiny_config):
    pol, _ = _policy(tiny_data, tiny_config())
    hist = _history(tiny_data)
    bad = list(hist)
    bad[-1] = Observation(bad[-1].images, np.array([np.nan, 0, 0]), bad[-1].tool_quat, bad[-1].joint_pos)
    with pytest.raises(PolicyInputError, match="non-finite"):
        pol.predict(bad)
    missing = [Observation({"wrist": o.images["wrist"]}, o.tool_pos, o.tool_quat, o.joint_pos) for o in hist]
    with pytest.raises(PolicyInputError, match="front"):
        pol.predict(missing)
    with torch.no_grad():
        pol.denoiser.final[-1].bias.fill_(float("nan"))
    with pytest.raises(PolicyOutputError, match="non-finite"):
        pol.predict(hist, seed=0)


def test_inference_steps_set_after_loading_sample_as_if_configured(tiny_data, tiny_config):
    """``set_inference_steps`` gives the DDIM chain a policy configured with that many steps runs:
    the same weights and seed predict the same poses, one denoiser call per step."""
    from scp_wbc.config import ConfigError

    pol, _ = _policy(tiny_data, tiny_config())
    ref, _ = _policy(tiny_data, tiny_config("diffusion.inference_steps=5"))
    ref.load_state_dict(pol.state_dict())
    hist = _history(tiny_data)
    sixteen = pol.predict(hist, seed=2)
    calls = []
    hook = pol.denoiser.register_forward_hook(lambda *_: calls.append(1))
    pol.set_inference_steps(5)
    five = pol.predict(hist, seed=2)
    hook.remove()
    assert len(calls) == 5 and pol.cfg.diffusion.inference_steps == 5
    np.testing.assert_array_equal(five.positions, ref.predict(hist, seed=2).positions)
    assert not np.allclose(five.positions, sixteen.positions)
    for bad in (0, pol.cfg.diffusion.train_steps + 1, 2.5):
        with pytest.raises(ConfigError, match="inference_steps"):
            pol.set_inference_steps(bad)
    assert pol.cfg.diffusion.inference_steps == 5  # a refused value changes nothing
    np.testing.assert_array_equal(pol.predict(hist, seed=2).positions, five.positions)


def test_proprio_noise_perturbs_training_only(tiny_data, tiny_config):
    from scp_wbc.config import ConfigError
    from scp_wbc.policy.config import apply_overrides
    from scp_wbc.policy.train import validation_loss

    with pytest.raises(ConfigError, match="train.proprio_noise"):
        tiny_config("train.proprio_noise=-0.1")
    plain, ds = _policy(tiny_data, tiny_config())
    noisy = DiffusionPolicy(tiny_config("train.proprio_noise=0.5"), ds.shape_meta)
    noisy.load_state_dict(plain.state_dict())
    batch = ds.get_batch(torch.arange(8))
    r0 = plain.training_randomness(8, torch.Generator().manual_seed(0))
    r1 = noisy.training_randomness(8, torch.Generator().manual_seed(0))
    assert "proprio_noise" not in r0  # the random stream of a run without it is unchanged
    assert r1["proprio_noise"].shape == (8, 2, ds.shape_meta.proprio_dim)
    assert 0.4 < float(r1["proprio_noise"].std()) < 0.6
    torch.testing.assert_close(r1["noise"], r0["noise"])
    # the noise reaches the loss; without it in the randomness, the two policies are the same
    no_noise = {k: v for k, v in r1.items() if k != "proprio_noise"}
    with torch.no_grad():
        base = float(plain.compute_loss(batch, r0))
        assert float(noisy.compute_loss(batch, r1)) != pytest.approx(base, rel=1e-4)
        assert float(noisy.compute_loss(batch, no_noise)) == pytest.approx(base, rel=1e-6)
    # validation measures the deployed condition (no noise), and inference never adds it
    assert validation_loss(noisy, ds, 4, 2, seed=0) == pytest.approx(validation_loss(plain, ds, 4, 2, seed=0), rel=1e-6)
    a = plain.predict(_history(tiny_data), seed=3)
    b = noisy.predict(_history(tiny_data), seed=3)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert apply_overrides(tiny_config(), ["train.proprio_noise=0.05"]).train.proprio_noise == 0.05


def test_tilt_noise_turns_the_observed_tool_orientation_in_training_only(tiny_data, tiny_config):
    from scp_wbc.config import ConfigError
    from scp_wbc.policy.diffusion import rotvec_to_matrix, tilt_rot6d
    from scp_wbc.policy.rotation import rot6d_to_matrix
    from scp_wbc.policy.train import validation_loss

    with pytest.raises(ConfigError, match="train.tilt_noise_deg"):
        tiny_config("train.tilt_noise_deg=-1")
    # the matrix exponential: 90 deg about z takes x to y
    rz = rotvec_to_matrix(torch.tensor([[0.0, 0.0, np.pi / 2]], dtype=torch.float64))[0]
    torch.testing.assert_close(rz @ torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64),
                               torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64))
    plain, ds = _policy(tiny_data, tiny_config())
    cfg = tiny_config("train.tilt_noise_deg=3.0", "train.proprio_noise=0.1")
    tilted = DiffusionPolicy(cfg, ds.shape_meta)
    tilted.load_state_dict(plain.state_dict())
    r0 = plain.training_randomness(64, torch.Generator().manual_seed(0))
    r1 = tilted.training_randomness(64, torch.Generator().manual_seed(0))
    assert "proprio_tilt" not in r0
    torch.testing.assert_close(r1["noise"], r0["noise"])
    rot = r1["proprio_tilt"]
    assert rot.shape == (64, 3, 3)
    torch.testing.assert_close(rot @ rot.transpose(1, 2), torch.eye(3).expand(64, 3, 3), atol=1e-5, rtol=0)
    angle = np.degrees(np.arccos(np.clip((np.einsum("bii->b", rot.numpy()) - 1) / 2, -1, 1)))
    # |rotvec| of a 3-D Gaussian of std 3 deg per axis: mean 3 * sqrt(8 / pi) = 4.8 deg
    assert 3.8 < angle.mean() < 5.8 and angle.max() < 20
    # the 6-D rotation of every observation step is that of rot @ R; position and joints untouched
    batch = ds.get_batch(torch.arange(8))
    prop = batch["proprio"].double()
    cols = ds.shape_meta.proprio_slice("tool_rot6d")
    assert cols is not None and cols.stop - cols.start == 6
    out = tilt_rot6d(prop, rot[:8].double(), cols)
    rest = [i for i in range(prop.shape[-1]) if not cols.start <= i < cols.stop]
    torch.testing.assert_close(out[..., rest], prop[..., rest])
    for b in range(8):
        for t in range(prop.shape[1]):
            want = rot[b].double().numpy() @ rot6d_to_matrix(prop[b, t, cols].numpy())
            np.testing.assert_allclose(rot6d_to_matrix(out[b, t, cols].numpy()), want, atol=1e-6)
    assert tilt_rot6d(prop, rot[:8].double(), None) is prop
    # it reaches the network's input; validation and inference see the orientation as observed
    r8 = tilted.training_randomness(8, torch.Generator().manual_seed(1))
    no_tilt = {k: v for k, v in r8.items() if k != "proprio_tilt"}
    with torch.no_grad():
        images = {c: v for c, v in batch["images"].items()}
        feat = tilted.encode_obs(images, batch["proprio"], None, None, r8["proprio_tilt"])
        same = tilted.encode_obs(images, batch["proprio"])
        assert float((feat - same).abs().max()) > 1e-3
        assert float(tilted.compute_loss(batch, r8)) != float(tilted.compute_loss(batch, no_tilt))
    assert validation_loss(tilted, ds, 4, 2, seed=0) == pytest.approx(validation_loss(plain, ds, 4, 2, seed=0),
                                                                      rel=1e-6)
    np.testing.assert_array_equal(plain.predict(_history(tiny_data), seed=3).positions,
                                  tilted.predict(_history(tiny_data), seed=3).positions)


def test_open_loop_errors_tell_what_the_prediction_rests_on(tiny_data, tiny_config):
    from scp_wbc.policy.train import open_loop_errors

    # average pooling: the tiny images leave a 1x1 feature map, whose spatial softmax is constant
    cfg = tiny_config("encoder.pooling=avg")
    pol, ds = _policy(tiny_data, cfg)
    both = open_loop_errors(pol, ds, n_samples=16, seed=0)
    assert both["swap_images_err_mm"] != pytest.approx(both["pos_err_mm"], rel=1e-6)
    assert both["swap_proprio_err_mm"] != pytest.approx(both["pos_err_mm"], rel=1e-6)
    assert both["tilt_shift_mm"] > 0 and both["tilt_deg"] == 2.0
    assert open_loop_errors(pol, ds, n_samples=16, seed=0, tilt_deg=0.0)["tilt_shift_mm"] < 1e-3
    with torch.no_grad():  # blind the policy: its cameras' features are constant
        for enc in pol.image_encoders.values():
            enc.out.weight.zero_()
    blind = open_loop_errors(pol, ds, n_samples=16, seed=0)
    assert blind["swap_images_err_mm"] == pytest.approx(blind["pos_err_mm"], rel=1e-6)
    assert blind["swap_proprio_err_mm"] != pytest.approx(blind["pos_err_mm"], rel=1e-6)
    pol, _ = _policy(tiny_data, cfg)
    with torch.no_grad():  # numb it: its proprioception features are constant
        pol.proprio_encoder.net[-1].weight.zero_()
    numb = open_loop_errors(pol, ds, n_samples=16, seed=0)
    assert numb["swap_proprio_err_mm"] == pytest.approx(numb["pos_err_mm"], rel=1e-6)
    assert numb["tilt_shift_mm"] < 1e-3  # it does not feel the tilt
    assert numb["swap_images_err_mm"] != pytest.approx(numb["pos_err_mm"], rel=1e-6)
