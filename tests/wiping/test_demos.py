"""Demonstration datasets: content, images showing the stains, crash recovery, bad input; eval CLI."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from scp_wbc.cli import main as cli_main
from scp_wbc.data.replay_buffer import ReplayBuffer, SchemaMismatchError, demos_schema
from scp_wbc.expert.demos import DemosError, episode_seed, generate_demos
from scp_wbc.expert.episode import EpisodeConfig, StainDrawer, start_configuration
from scp_wbc.robot import load_robot
from scp_wbc.sim.stains import StainField
from scp_wbc.sim.task import load_task

BUDGET = 7.0


@pytest.fixture(scope="module")
def small_task_file(tmp_path_factory):
    """The whiteboard with one fixed small blob under the approach point (short episodes)."""
    src = Path(load_task("whiteboard").source)
    data = yaml.safe_load(src.read_text())
    data["name"] = "whiteboard_small"
    data["stains"]["layout"] = [{"kind": "blob", "points": [[0.07, 0.1]], "radii": [0.025, 0.02], "passes": 1}]
    data["episode"]["time_budget"] = BUDGET
    path = tmp_path_factory.mktemp("task") / "whiteboard_small.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture(scope="module")
def setup(small_task_file):
    return load_task(small_task_file), load_robot("iiwa14")


@pytest.fixture(scope="module")
def dataset(setup, tmp_path_factory):
    task, robot = setup
    out = tmp_path_factory.mktemp("demos") / "wb.zarr"
    rep = generate_demos(task, robot, 2, 0, out)
    return out, rep


def test_dataset_layout_and_metadata(dataset, setup):
    task, robot = setup
    out, rep = dataset
    assert rep.episodes == 2 and rep.failed == 0
    rb = ReplayBuffer.open(out, "r", demos_schema(robot.n, task.cameras.names, task.cameras.size))
    a = rb.attrs
    assert a["task"] == "whiteboard_small" and a["robot"] == "iiwa14" and a["low_dim_hz"] == 120.0
    assert a["image_hz"] == 10.0 and a["camera_names"] == ["wrist", "front", "side"]
    for i in range(2):
        ep = rb.get_episode(i)
        meta = ep.meta
        assert meta["success"] is True and meta["seed"] == episode_seed(0, i)
        assert meta["wipe_count"] >= 1.0 and meta["stain_layout"][0]["kind"] == "blob"
        t = ep.low_dim["time"]
        # 120 Hz low-dim stream, 10 Hz images aligned to it
        assert np.median(np.diff(t)) == pytest.approx(1 / 120, abs=1e-3)
        assert np.allclose(np.diff(ep.obs_time), 0.1, atol=1e-6)
        np.testing.assert_allclose(t[ep.obs_index], ep.obs_time, atol=1e-9)
        q = ep.low_dim["tool_quat"]
        assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-4)
        assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0)  # sign-consistent
        c = ep.low_dim["in_contact"]
        assert c.any() and not c[0]
        # in contact, the estimated and the true normal force agree roughly
        fe, fg = ep.low_dim["force_est"][c], ep.low_dim["force_gt"][c]
        assert abs(np.median(fe) - np.median(fg)) < 3.0
        assert ep.images["front"].shape[1:] == (*task.cameras.size, 3)


def _renders(plant, field, drawer, q):
    """Camera images at ``q`` with the stains drawn and with a clean surface."""
    plant.reset(q)
    field.reset()
    drawer.draw(force=True)
    stained = {c: plant.render(c).astype(int) for c in plant.camera_names}
    field.dirty[:] = False
    field.version += 1
    drawer.draw()
    clean = {c: plant.render(c).astype(int) for c in plant.camera_names}
    return stained, clean


def test_images_show_the_stains(dataset, setup):
    """The first image shows the stain where it is visible; the last (after cleaning) does not."""
    task, robot = setup
    out, _ = dataset
    from scp_wbc.sim.plant import Plant

    ep = ReplayBuffer.open(out, "r").get_episode(0)
    q = ep.low_dim["joint_pos"].astype(float)
    plant = Plant(robot, task, render_size=tuple(task.cameras.size))
    try:
        field = StainField(task.stains.layout, plant.surface.size, task.stains.cell_size)
        drawer = StainDrawer(plant, field, task.stains.color)
        for k, must_show in ((0, True), (-1, False)):
            stained, clean = _renders(plant, field, drawer, q[ep.obs_index[k]])
            regions = {c: np.abs(stained[c] - clean[c]).sum(axis=2) > 60 for c in stained}
            cam = max(regions, key=lambda c: regions[c].sum())
            region = regions[cam]
            assert region.sum() > 5, "the stain is visible in a camera"
            img = ep.images[cam][k].astype(int)
            d_stained = np.abs(img - stained[cam]).sum(axis=2)[region]
            d_clean = np.abs(img - clean[cam]).sum(axis=2)[region]
            if must_show:
                assert np.mean(d_stained < d_clean) > 0.9
            else:
                assert np.mean(d_clean < d_stained) > 0.9
    finally:
        plant.close()


def test_killed_mid_write_reopens_with_complete_episodes_and_resumes(setup, tmp_path, monkeypatch):
    task, robot = setup
    out = tmp_path / "crash.zarr"
    calls = {"n": 0}
    real_commit = ReplayBuffer._commit

    def crashing_commit(self, record):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt("killed")
        return real_commit(self, record)

    monkeypatch.setattr(ReplayBuffer, "_commit", crashing_commit)
    with pytest.raises(KeyboardInterrupt):
        generate_demos(task, robot, 2, 5, out, episode_config=EpisodeConfig(time_budget=BUDGET))
    monkeypatch.setattr(ReplayBuffer, "_commit", real_commit)
    rb = ReplayBuffer.open(out, "r")
    assert rb.n_episodes == 1
    n1 = rb.n_steps
    assert ReplayBuffer.open(out, "a").read_low_dim("time").shape[0] == n1  # uncommitted payload dropped
    rep = generate_demos(task, robot, 2, 5, out, episode_config=EpisodeConfig(time_budget=BUDGET))
    assert rep.episodes == 2 and rep.written == 1
    rb = ReplayBuffer.open(out, "r")
    assert [rb.episode_meta(i)["seed"] for i in range(2)] == [episode_seed(5, 0), episode_seed(5, 1)]
    assert rb.episode_ends[0] == n1


def test_workers_write_the_dataset_one_process_writes(dataset, setup, tmp_path):
    """Two worker processes write the single process's dataset, every array bit for bit; the
    attempt run ahead of the last one needed is dropped and its worker ended."""
    import multiprocessing as mp

    task, robot = setup
    one, _ = dataset
    before = set(mp.active_children())
    out = tmp_path / "two.zarr"
    rep = generate_demos(task, robot, 2, 0, out, workers=2)
    assert rep.episodes == rep.written == rep.attempts == 2 and rep.failed == 0
    assert set(mp.active_children()) <= before
    a, b = ReplayBuffer.open(one, "r"), ReplayBuffer.open(out, "r")
    assert a.fingerprint() == b.fingerprint()  # episode ends, metadata (seeds, wipe counts)
    for i in range(2):
        ea, eb = a.get_episode(i), b.get_episode(i)
        assert sorted(ea.low_dim) == sorted(eb.low_dim) and sorted(ea.images) == sorted(eb.images)
        for name in ea.low_dim:
            np.testing.assert_array_equal(ea.low_dim[name], eb.low_dim[name], err_msg=name)
        for cam in ea.images:
            np.testing.assert_array_equal(ea.images[cam], eb.images[cam], err_msg=cam)
        np.testing.assert_array_equal(ea.obs_time, eb.obs_time)


def test_a_worker_that_cannot_record_is_an_error_and_writes_nothing(setup, tmp_path):
    """A worker that cannot build its plant ends; the writer says so and the dataset stays empty."""
    import copy
    import multiprocessing as mp

    task, robot = setup
    broken = copy.deepcopy(task)
    broken.surface.type = "no-such-surface"  # only the workers build a plant from it
    out = tmp_path / "broken.zarr"
    with pytest.raises(DemosError, match="worker demos-worker-[01] ended with exit code"):
        generate_demos(broken, robot, 2, 0, out, workers=2)
    assert not mp.active_children()
    assert ReplayBuffer.open(out, "r").n_episodes == 0


def test_bad_input(setup, tmp_path, capsys, small_task_file):
    task, robot = setup
    with pytest.raises(DemosError, match="episodes"):
        generate_demos(task, robot, 0, 0, tmp_path / "x.zarr")
    with pytest.raises(DemosError, match="workers"):
        generate_demos(task, robot, 1, 0, tmp_path / "x.zarr", workers=0)
    assert not (tmp_path / "x.zarr").exists()
    other = tmp_path / "other.zarr"
    ReplayBuffer.create(other, {"task": "x"}, demos_schema(6, ["front"], (32, 32)))
    with pytest.raises(SchemaMismatchError):
        generate_demos(task, robot, 1, 0, other)
    assert cli_main(["demos", "--task", str(small_task_file), "--episodes", "0", "--out", str(tmp_path / "y")]) == 2
    assert "episodes" in capsys.readouterr().err


def test_eval_cli_writes_results(small_task_file, tmp_path):
    out = tmp_path / "ev"
    rc = cli_main(["eval", "--task", str(small_task_file), "--robot", "iiwa14", "--method", "expert",
                   "--groups", "1", "--trials", "1", "--out", str(out), "--no-progress"])
    assert rc == 0
    recs = json.loads((out / "results.json").read_text())
    assert len(recs) == 1
    r = recs[0]
    for k in ("task", "robot", "method", "success_mean", "success_std", "awt", "sae_pos_mm", "sae_ori_deg",
              "peak_acc", "unsafe_events", "trials", "seed", "config", "version"):
        assert k in r
    assert r["task"] == "whiteboard_small" and r["method"] == "expert" and r["trials"] == 1
    assert r["config"]["controller_defaults"] == 3
    assert r["success_mean"] == 1.0 and r["awt"] >= 1.0 and r["unsafe_events"] == 0
    assert 0.0 < r["sae_pos_mm"] < 15.0 and r["sae_ori_deg"] < 10.0
    assert cli_main(["eval", "--task", str(small_task_file), "--method", "nope", "--out", str(out)]) == 2


def test_controller_options_are_applied_and_recorded(small_task_file, tmp_path, capsys):
    out = tmp_path / "opt.zarr"
    assert cli_main(["demos", "--task", str(small_task_file), "--episodes", "1", "--out", str(out), "--no-progress",
                     "--controller-option", "normal_alignment.kpp=1"]) == 2
    assert "normal_alignment.kpp" in capsys.readouterr().err and not out.exists()
    opt = "normal_alignment.follow_reference=false"
    assert cli_main(["demos", "--task", str(small_task_file), "--episodes", "1", "--out", str(out), "--no-progress",
                     "--controller-option", opt]) == 0
    assert ReplayBuffer.open(out, "r").attrs["controller_options"] == [opt]
    # the same dataset without the option is another dataset: not resumed into
    assert cli_main(["demos", "--task", str(small_task_file), "--episodes", "2", "--out", str(out),
                     "--no-progress"]) != 0
    assert ReplayBuffer.open(out, "r").n_episodes == 1


@pytest.mark.parametrize("revision", [1, 2])
def test_a_dataset_of_the_earlier_controller_defaults_goes_on_only_under_that_controller(small_task_file, tmp_path,
                                                                                          capsys, revision):
    """Recorded before the friction feed-forward was on by default (revision 1: no
    ``controller_defaults`` stored) or before the impedance law rotated a tool-frame stiffness
    (revision 2): resumed with its own options plus those that restore its revision (the same
    controller), refused with its options alone (today's defaults would change the controller
    mid-dataset). The dataset keeps what it stored."""
    import zarr

    from scp_wbc.control import defaults_options

    out = tmp_path / f"rev{revision}.zarr"
    opt = "normal_alignment.follow_reference=false"
    args = ["demos", "--task", str(small_task_file), "--out", str(out), "--no-progress", "--controller-option", opt]
    assert cli_main(args + ["--episodes", "1"]) == 0
    assert ReplayBuffer.open(out, "r").attrs["controller_defaults"] == 3
    root = zarr.open_group(str(out), mode="r+")
    if revision == 1:
        del root.attrs["controller_defaults"]  # as the earlier code wrote it
    else:
        root.attrs["controller_defaults"] = 2
    assert cli_main(args + ["--episodes", "2"]) == 2
    assert "impedance.rotate_stiffness=false" in capsys.readouterr().err
    assert ReplayBuffer.open(out, "r").n_episodes == 1
    restore = [a for o in reversed(defaults_options(revision)) for a in ("--controller-option", o)]
    assert cli_main(args + ["--episodes", "2"] + restore) == 0
    rb = ReplayBuffer.open(out, "r")
    assert rb.n_episodes == 2 and rb.attrs["controller_options"] == [opt]
    assert rb.attrs.get("controller_defaults") == (None if revision == 1 else 2)


def test_draw_start_covers_the_stain_region_at_the_asked_share_and_heights(setup):
    """About ``fraction`` of the episodes draw a start, each over the placement region at a
    height in range; the same episode seed draws the same start; fraction 0 draws none."""
    from scp_wbc.config import ConfigError
    from scp_wbc.expert.start import StartSpread, draw_start

    task, _ = setup
    spread = StartSpread(fraction=0.5, height=(0.03, 0.08))
    starts = [draw_start(spread, task, episode_seed(3, k)) for k in range(400)]
    drawn = [s for s in starts if s is not None]
    assert 160 < len(drawn) < 240
    x0, x1, y0, y1 = task.stains.placement_region(tuple(task.surface.size))
    xs, ys, hs = np.array(drawn).T
    assert xs.min() >= x0 and xs.max() <= x1 and ys.min() >= y0 and ys.max() <= y1
    assert hs.min() >= 0.03 and hs.max() <= 0.08 and np.ptp(xs) > 0.5 * (x1 - x0)
    assert draw_start(spread, task, episode_seed(3, 7)) == starts[7]
    assert draw_start(StartSpread(), task, episode_seed(3, 7)) is None
    with pytest.raises(ConfigError, match="fraction"):
        StartSpread(fraction=1.5).validate()
    with pytest.raises(ConfigError, match="height"):
        StartSpread(fraction=0.5, height=(0.1, 0.05)).validate()


#: a stain option: the small task's blob moved and made to need two passes
LAYOUT = "layout=[{kind: blob, points: [[0.0, 0.05]], radii: [0.02, 0.02], passes: 2}]"


def test_a_spread_dataset_starts_where_it_records_and_resumes_only_as_recorded(small_task_file, tmp_path, capsys):
    """``--start-spread 1`` starts every episode with the tool at its recorded start (local x, y
    and height above the surface), not at the approach pose; the stain options are applied and
    stored; the dataset goes on only with the same options."""
    from scp_wbc.sim.task import load_task

    task = load_task(small_task_file)
    surface = task.make_surface(load_robot("iiwa14").base_pose)
    out = tmp_path / "spread.zarr"
    base = ["demos", "--task", str(small_task_file), "--out", str(out), "--no-progress", "--time-budget", "14"]
    spread, stains = ["--start-spread", "1", "--start-height", "0.03", "0.06"], ["--stain-option", LAYOUT]
    args = base + spread + stains
    assert cli_main(args + ["--episodes", "2"]) == 0
    rb = ReplayBuffer.open(out, "r")
    assert rb.attrs["start_spread"] == {"fraction": 1.0, "height": [0.03, 0.06]}
    assert rb.attrs["stain_options"] == [LAYOUT]
    firsts = []
    for i in range(rb.n_episodes):
        ep = rb.get_episode(i)
        x, y, h = ep.meta["start"]
        px, py, d = surface.project(ep.low_dim["tool_pos"][0].astype(float))
        assert float(px) == pytest.approx(x, abs=3e-3) and float(py) == pytest.approx(y, abs=3e-3)
        assert float(d) == pytest.approx(h, abs=3e-3)
        assert ep.meta["stain_layout"][0]["points"] == [[0.0, 0.05]] and ep.meta["stain_layout"][0]["passes"] == 2
        assert ep.meta["success"]
        firsts.append(ep.low_dim["tool_pos"][0])
    assert np.linalg.norm(firsts[0] - firsts[1]) > 0.01  # two draws, two starts
    for other in (base + stains, base + spread):
        assert cli_main(other + ["--episodes", "3"]) == 2
        assert "another --out" in capsys.readouterr().err
    assert ReplayBuffer.open(out, "r").n_episodes == 2
    assert cli_main(args + ["--episodes", "1", "--stain-option", "passes=[0, 1]"]) == 2
    assert "passes" in capsys.readouterr().err


def test_a_drawn_start_out_of_reach_starts_at_the_approach_pose_and_says_so(setup, tmp_path, monkeypatch, caplog):
    """When no configuration reaches the drawn start, the episode starts at the approach pose,
    records ``start: null`` and a warning names the attempt."""
    import logging

    from scp_wbc.expert import demos
    from scp_wbc.expert.start import StartSpread
    from scp_wbc.robot.ik import IKError

    task, robot = setup
    approach = start_configuration(robot, task)

    def unreachable(robot_, task_, seed=0):
        if task_ is not task:
            raise IKError("out of reach")
        return approach

    monkeypatch.setattr(demos, "start_configuration", unreachable)
    out = tmp_path / "far.zarr"
    with caplog.at_level(logging.WARNING, logger="scp_wbc.expert.demos"):
        generate_demos(task, robot, 1, 0, out, episode_config=EpisodeConfig(time_budget=BUDGET),
                       start_spread=StartSpread(fraction=1.0))
    ep = ReplayBuffer.open(out, "r").get_episode(0)
    assert ep.meta["start"] is None and "attempt 0 starts at the approach pose" in caplog.text
    np.testing.assert_allclose(ep.low_dim["joint_pos"][0], approach, atol=1e-6)
