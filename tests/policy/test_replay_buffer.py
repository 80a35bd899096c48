"""Replay buffer: round trip, crash recovery, schema checks, fingerprint."""

from __future__ import annotations

import numpy as np
import pytest
import zarr

from scp_wbc.data import ReplayBuffer, ReplayBufferError, SchemaMismatchError, demos_schema
from scp_wbc.data.synthetic import synthetic_episode, write_synthetic_dataset

CAMS = ("wrist", "front")
SIZE = (16, 16)


def _episode(seed: int, duration: float = 1.0) -> dict:
    return synthetic_episode(np.random.default_rng(seed), duration=duration, camera_names=CAMS, image_size=SIZE)


def _create(path):
    attrs = {"task": "t", "robot": "r", "camera_names": list(CAMS), "image_size": list(SIZE),
             "low_dim_hz": 120, "image_hz": 10}
    return ReplayBuffer.create(path, attrs, demos_schema(7, CAMS, SIZE))


def test_round_trip(tmp_path):
    rb = _create(tmp_path / "b")
    eps = [_episode(0, 1.0), _episode(1, 1.5)]
    for i, ep in enumerate(eps):
        assert rb.append_episode(**ep, meta={"seed": i, "success": bool(i)}) == i
    rb2 = ReplayBuffer.open(tmp_path / "b", "r", schema=demos_schema(7, CAMS, SIZE))
    assert rb2.n_episodes == 2
    assert list(rb2.episode_ends) == [120, 300]
    assert rb2.attrs["schema"] == "scp-wbc/demos/1"
    assert rb2.attrs["camera_names"] == list(CAMS)
    for i, ep in enumerate(eps):
        got = rb2.get_episode(i)
        for k, v in ep["low_dim"].items():
            np.testing.assert_array_equal(got.low_dim[k], np.asarray(v).astype(got.low_dim[k].dtype))
        for k, v in ep["images"].items():
            np.testing.assert_array_equal(got.images[k], v)
        np.testing.assert_array_equal(got.obs_index, ep["obs_index"])
        np.testing.assert_allclose(got.obs_time, ep["obs_time"])
        assert rb2.episode_meta(i)["seed"] == i
        assert rb2.episode_meta(i)["n_images"] == len(ep["obs_index"])
    # stored obs_index is global
    assert rb2.read_obs("obs_index")[len(eps[0]["obs_index"])] == 120
    with pytest.raises(ReplayBufferError):
        rb2.append_episode(**eps[0])


def test_crash_mid_write_recovers_complete_episodes(tmp_path):
    rb = _create(tmp_path / "b")
    rb.append_episode(**_episode(0), meta={"seed": 0})
    fp = rb.fingerprint()
    # payload written, commit never happens (crash)
    rb._write_payload(**_episode(1), meta={"seed": 1})
    raw = zarr.open_group(str(tmp_path / "b"), mode="r")
    assert raw["data/tool_pos"].shape[0] == 240
    ro = ReplayBuffer.open(tmp_path / "b", "r")
    assert ro.n_episodes == 1 and ro.n_steps == 120 and ro.read_low_dim("tool_pos").shape == (120, 3)
    assert ro.fingerprint() == fp
    rw = ReplayBuffer.open(tmp_path / "b", "a")
    raw = zarr.open_group(str(tmp_path / "b"), mode="r")
    assert raw["data/tool_pos"].shape[0] == 120
    assert raw["obs/wrist"].shape[0] == 10
    rw.append_episode(**_episode(2), meta={"seed": 2})
    again = ReplayBuffer.open(tmp_path / "b")
    assert again.n_episodes == 2
    assert [m["seed"] for m in again.attrs["episodes"]] == [0, 2]
    np.testing.assert_array_equal(again.get_episode(1).low_dim["tool_pos"], _episode(2)["low_dim"]["tool_pos"])


def test_crash_after_attrs_before_episode_ends(tmp_path):
    rb = _create(tmp_path / "b")
    rb.append_episode(**_episode(0), meta={"seed": 0})
    record = rb._write_payload(**_episode(1), meta={"seed": 1})
    root = zarr.open_group(str(tmp_path / "b"), mode="r+")
    root.attrs["episodes"] = [*root.attrs["episodes"], record]
    root["meta/obs_episode_ends"].append(np.array([20]))
    rw = ReplayBuffer.open(tmp_path / "b", "a")
    assert rw.n_episodes == 1 and len(rw.attrs["episodes"]) == 1
    assert zarr.open_group(str(tmp_path / "b"), mode="r")["meta/obs_episode_ends"].shape == (1,)


def test_schema_mismatch_and_bad_input(tmp_path):
    rb = _create(tmp_path / "b")
    with pytest.raises(SchemaMismatchError, match="obs/wrist"):
        ReplayBuffer.open(tmp_path / "b", "r", schema=demos_schema(7, CAMS, (32, 32)))
    with pytest.raises(SchemaMismatchError, match="joint_pos"):
        ReplayBuffer.open(tmp_path / "b", "r", schema=demos_schema(6, CAMS, SIZE))
    with pytest.raises(SchemaMismatchError):
        ReplayBuffer.open_or_create(tmp_path / "b", {"task": "t"}, demos_schema(7, ("front",), SIZE))
    with pytest.raises(ReplayBufferError, match="already exists"):
        _create(tmp_path / "b")
    with pytest.raises(ReplayBufferError, match="does not exist"):
        ReplayBuffer.open(tmp_path / "nothing")
    root = zarr.open_group(str(tmp_path / "other"), mode="w")
    root.attrs["schema"] = "someone-else/2"
    with pytest.raises(ReplayBufferError):
        ReplayBuffer.open(tmp_path / "other")
    ep = _episode(0)
    bad = dict(ep, low_dim={k: v for k, v in ep["low_dim"].items() if k != "force_est"})
    with pytest.raises(ReplayBufferError, match="force_est"):
        rb.append_episode(**bad)
    bad = dict(ep, obs_index=ep["obs_index"] + 1000)
    with pytest.raises(ReplayBufferError, match="episode-relative"):
        rb.append_episode(**bad)
    assert rb.n_episodes == 0


def test_fingerprint_changes_with_content(tmp_path):
    a = write_synthetic_dataset(tmp_path / "a", 2, seed=0, image_size=SIZE, duration=1.0)
    b = write_synthetic_dataset(tmp_path / "b", 2, seed=0, image_size=SIZE, duration=1.0)
    c = write_synthetic_dataset(tmp_path / "c", 3, seed=0, image_size=SIZE, duration=1.0)
    assert a.fingerprint() == b.fingerprint() != c.fingerprint()
    assert ReplayBuffer.open(tmp_path / "a").fingerprint() == a.fingerprint()
