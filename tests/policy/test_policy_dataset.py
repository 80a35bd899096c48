import numpy as np
import pytest
import torch

from scp_wbc.config import ConfigError
from scp_wbc.data import ReplayBuffer
from scp_wbc.policy.config import AcpLabelConfig
from scp_wbc.policy.dataset import SequenceDataset, acp_labels, split_episodes
from scp_wbc.policy.rotation import quat_to_rot6d


def test_samples_and_padding_at_borders(tiny_data, tiny_config):
    cfg = tiny_config()
    rb = ReplayBuffer.open(tiny_data)
    ds = SequenceDataset(rb, cfg, episodes=[0, 2])
    ep0, ep2 = rb.get_episode(0), rb.get_episode(2)
    k0, k2 = ep0.n_images, ep2.n_images
    assert len(ds) == k0 + k2
    # first sample of episode 2: observation padded by repeating its first step
    first = k0
    b = ds.get_batch([first])
    pos0 = ep2.low_dim["tool_pos"][ep2.obs_index[0]]
    np.testing.assert_allclose(b["proprio"][0, 0, :3], pos0, atol=1e-6)
    np.testing.assert_allclose(b["proprio"][0, 1, :3], pos0, atol=1e-6)
    for cam in cfg.encoder.cameras:
        img = torch.from_numpy(ep2.images[cam][0]).permute(2, 0, 1)
        assert torch.equal(b["images"][cam][0, 0], img) and torch.equal(b["images"][cam][0, 1], img)
    # actions are the next 16 image-rate tool poses
    expect = ep2.low_dim["tool_pos"][ep2.obs_index[1:17]]
    np.testing.assert_allclose(b["action"][0, :, :3], expect, atol=1e-6)
    np.testing.assert_allclose(b["action"][0, :, 3:9],
                               quat_to_rot6d(ep2.low_dim["tool_quat"][ep2.obs_index[1:17]]), atol=1e-6)
    # last samples of episode 0: actions padded with its last pose (never episode 2's)
    b = ds.get_batch([k0 - 3])
    last = ep0.low_dim["tool_pos"][ep0.obs_index[-1]]
    np.testing.assert_allclose(b["action"][0, :2, :3], ep0.low_dim["tool_pos"][ep0.obs_index[-2:]], atol=1e-6)
    np.testing.assert_allclose(b["action"][0, 2:, :3], np.broadcast_to(last, (14, 3)), atol=1e-6)
    # a mid-episode observation has two distinct steps k-1, k
    b = ds.get_batch([5])
    np.testing.assert_allclose(b["proprio"][0, :, :3], ep0.low_dim["tool_pos"][ep0.obs_index[4:6]], atol=1e-6)
    assert b["action"].shape == (1, 16, cfg.action_dim)
    assert b["proprio"].shape == (1, 2, ds.shape_meta.proprio_dim)


def test_extra_channels_and_acp_labels(tiny_data, tiny_config):
    acp = AcpLabelConfig(k_max=1000.0, k_min=200.0, f_low=2.0, f_high=12.0)
    q_down = np.array([[0.0, 1.0, 0.0, 0.0]] * 4)  # tool z = world -z
    k, off = acp_labels(np.array([0.0, 2.0, 7.0, 20.0]), q_down, acp)
    np.testing.assert_allclose(k, [1000.0, 1000.0, 600.0, 200.0])
    np.testing.assert_allclose(off[:, 2], -np.array([0.0, 2.0, 7.0, 20.0]) / k)
    np.testing.assert_allclose(off[:, :2], 0.0, atol=1e-12)
    cfg = tiny_config()
    rb = ReplayBuffer.open(tiny_data)
    ds = SequenceDataset(rb, cfg, episodes=[1])
    ep = rb.get_episode(1)
    b = ds.get_batch([3])
    f = ep.low_dim["force_est"][ep.obs_index[4:20]]
    np.testing.assert_allclose(b["action"][0, :, 9], f, atol=1e-5)
    kk, oo = acp_labels(f, ep.low_dim["tool_quat"][ep.obs_index[4:20]], cfg.acp)
    np.testing.assert_allclose(b["action"][0, :, 10], kk, rtol=1e-5)
    np.testing.assert_allclose(b["action"][0, :, 11:14], oo, atol=1e-6)


def test_split_and_errors(tiny_data, tiny_config):
    tr, va = split_episodes(10, 0.2, seed=1)
    assert len(va) == 2 and not set(tr) & set(va) and sorted(tr + va) == list(range(10))
    assert split_episodes(10, 0.2, seed=1) == (tr, va)
    assert split_episodes(3, 0.1, seed=0)[1] != []  # at least one validation episode
    assert split_episodes(1, 0.5, seed=0) == ([0], [])
    with pytest.raises(ConfigError, match="cameras"):
        SequenceDataset(tiny_data, tiny_config("encoder.cameras=[wrist,side]"))


def test_resize_when_image_size_differs(tiny_data, tiny_config):
    cfg = tiny_config("encoder.image_size=[24,24]", "encoder.crop=[20,20]")
    ds = SequenceDataset(tiny_data, cfg, episodes=[0])
    assert ds.images["wrist"].shape[1:] == (3, 24, 24)
