"""Merging demonstration datasets: order and content kept, sources recorded, mismatches refused,
an interrupted merge leaves nothing at ``out``."""

from __future__ import annotations

import numpy as np
import pytest

from scp_wbc.cli import main as cli_main
from scp_wbc.data import ReplayBuffer, ReplayBufferError, SchemaMismatchError
from scp_wbc.data.merge import merge_datasets
from scp_wbc.data.synthetic import write_synthetic_dataset

SIZE = (16, 16)


def _same_episode(a, b) -> bool:
    return (all(np.array_equal(a.low_dim[k], b.low_dim[k]) for k in a.low_dim)
            and all(np.array_equal(a.images[k], b.images[k]) for k in a.images)
            and np.array_equal(a.obs_index, b.obs_index) and np.array_equal(a.obs_time, b.obs_time))


def test_the_merged_dataset_holds_every_episode_in_order_and_names_its_source(tmp_path):
    a = write_synthetic_dataset(tmp_path / "a", 2, seed=0, image_size=SIZE, duration=1.0)
    b = write_synthetic_dataset(tmp_path / "b", 3, seed=1, image_size=SIZE, duration=1.5)
    m = merge_datasets([tmp_path / "a", tmp_path / "b"], tmp_path / "m")
    assert m.n_episodes == 5 and m.n_steps == a.n_steps + b.n_steps and m.n_images == a.n_images + b.n_images
    pairs = [(a, 0), (a, 1), (b, 0), (b, 1), (b, 2)]
    for j, (src, i) in enumerate(pairs):
        assert _same_episode(src.get_episode(i), m.get_episode(j))
        meta = m.episode_meta(j)
        assert (meta["source"], meta["source_episode"]) == (0 if src is a else 1, i)
    assert m.attrs["generator"] == "merged" and m.attrs["task"] == "synthetic"
    assert [s["fingerprint"] for s in m.attrs["sources"]] == [a.fingerprint(), b.fingerprint()]
    assert [s["episodes"] for s in m.attrs["sources"]] == [2, 3]
    assert not (tmp_path / "m.partial").exists()


def test_datasets_that_observe_differently_are_not_merged(tmp_path):
    write_synthetic_dataset(tmp_path / "a", 1, seed=0, image_size=SIZE, duration=1.0)
    write_synthetic_dataset(tmp_path / "hz", 1, seed=0, image_size=SIZE, duration=1.0, image_hz=5)
    write_synthetic_dataset(tmp_path / "big", 1, seed=0, image_size=(24, 24), duration=1.0)
    with pytest.raises(SchemaMismatchError, match="image_hz"):
        merge_datasets([tmp_path / "a", tmp_path / "hz"], tmp_path / "m")
    with pytest.raises(SchemaMismatchError, match="schema"):
        merge_datasets([tmp_path / "a", tmp_path / "big"], tmp_path / "m")
    with pytest.raises(ReplayBufferError, match="at least two"):
        merge_datasets([tmp_path / "a"], tmp_path / "m")
    with pytest.raises(ReplayBufferError, match="one of the datasets"):
        merge_datasets([tmp_path / "a", tmp_path / "a"], tmp_path / "a")
    assert not (tmp_path / "m").exists()
    assert ReplayBuffer.open(tmp_path / "a").n_episodes == 1


def test_an_interrupted_merge_leaves_no_dataset_and_a_second_one_completes(tmp_path, monkeypatch):
    for name, seed in (("a", 0), ("b", 1)):
        write_synthetic_dataset(tmp_path / name, 2, seed=seed, image_size=SIZE, duration=1.0)
    real = ReplayBuffer.append_episode
    calls = {"n": 0}

    def failing(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(self, *args, **kwargs)

    monkeypatch.setattr(ReplayBuffer, "append_episode", failing)
    with pytest.raises(KeyboardInterrupt):
        merge_datasets([tmp_path / "a", tmp_path / "b"], tmp_path / "m")
    assert not (tmp_path / "m").exists() and (tmp_path / "m.partial").exists()
    monkeypatch.setattr(ReplayBuffer, "append_episode", real)
    assert cli_main(["demos-merge", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "m")]) == 0
    assert ReplayBuffer.open(tmp_path / "m").n_episodes == 4 and not (tmp_path / "m.partial").exists()


def test_a_merge_already_made_from_the_same_datasets_is_left_and_any_other_is_refused(tmp_path):
    for name, seed in (("a", 0), ("b", 1), ("c", 2)):
        write_synthetic_dataset(tmp_path / name, 2, seed=seed, image_size=SIZE, duration=1.0)
    args = ["demos-merge", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "m")]
    assert cli_main(args) == 0
    before = ReplayBuffer.open(tmp_path / "m").fingerprint()
    stamp = {f: f.stat().st_mtime_ns for f in (tmp_path / "m").rglob("*") if f.is_file()}
    assert cli_main(args) == 0  # the same sources as they are: nothing is written
    assert {f: f.stat().st_mtime_ns for f in (tmp_path / "m").rglob("*") if f.is_file()} == stamp
    with pytest.raises(ReplayBufferError, match="other data than .*c now holds"):
        merge_datasets([tmp_path / "a", tmp_path / "c"], tmp_path / "m")
    with pytest.raises(ReplayBufferError, match="2 datasets, not these 3"):
        merge_datasets([tmp_path / "a", tmp_path / "b", tmp_path / "c"], tmp_path / "m")
    with pytest.raises(ReplayBufferError, match="other data than"):
        merge_datasets([tmp_path / "b", tmp_path / "a"], tmp_path / "m")  # order counts
    write_synthetic_dataset(tmp_path / "b", 1, seed=3, image_size=SIZE, duration=1.0)  # b rewritten
    assert cli_main(args) == 2
    with pytest.raises(ReplayBufferError, match="not a merged dataset"):
        merge_datasets([tmp_path / "a", tmp_path / "b"], tmp_path / "c")
    assert ReplayBuffer.open(tmp_path / "m").fingerprint() == before
    assert ReplayBuffer.open(tmp_path / "c").n_episodes == 2
