"""What the cameras show of the stain a trial left (``scp_wbc.eval.residue``)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from types import SimpleNamespace

import numpy as np
import pytest

from scp_wbc.eval.metrics import residue_pixels, residue_unseen
from scp_wbc.eval.residue import dirty_mask, log_residue_views, residue_views, seen
from scp_wbc.sim.stains import StainField, StainShape, layout_to_json

CAMERAS = ["wrist", "front", "side"]


@pytest.fixture(scope="module")
def board():
    from scp_wbc.expert.episode import prepare_robot_and_plant, start_configuration
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.task import load_task
    from scp_wbc.sim.tools import mount_tool

    task = load_task("whiteboard")
    robot = load_robot("iiwa14")
    mount_tool(robot, task.tool)
    plant = prepare_robot_and_plant(robot, task, seed=0)
    q0 = start_configuration(robot, task, seed=0)
    plant.reset(q0)
    yield task, plant, q0
    plant.close()


def _texture(task, plant, field):
    from scp_wbc.expert.episode import StainDrawer

    before = plant.stain_texture()
    StainDrawer(plant, field, task.stains.color).draw(force=True)
    img = plant.stain_texture()
    plant.set_stain_texture(before)
    return img


def _blob(task, radius=0.04, at=(0.0, 0.05)):
    return StainField([StainShape("blob", [at], radii=(radius, radius))], task.surface.size, task.stains.cell_size)


def test_a_stain_shows_in_every_camera_and_a_clean_surface_in_none(board):
    task, plant, q0 = board
    field = _blob(task)
    shown, clean = _texture(task, plant, field), plant.base_texture()
    before = plant.stain_texture()
    views = residue_views(plant, shown, clean, CAMERAS)
    assert [v.camera for v in views] == CAMERAS
    # a 8 cm blob: tens of pixels in the fixed cameras (a 5 mm cell is ~0.5 px there), more from the wrist
    assert all(v.pixels > 10 and v.max_delta > 300 and v.in_crop == v.pixels for v in views)
    assert seen(views)
    none = residue_views(plant, clean, clean, CAMERAS)
    assert all(v.pixels == 0 and v.max_delta == 0 for v in none) and not seen(none)
    np.testing.assert_array_equal(plant.stain_texture(), before)  # the texture shown is restored


def test_one_cell_is_under_a_few_pixels_in_the_fixed_cameras(board):
    task, plant, _ = board
    big = _blob(task)
    one = _blob(task)
    one.dirty[:] = False
    i, j = np.argwhere(big.dirty)[len(np.argwhere(big.dirty)) // 2]
    one.dirty[i, j] = True
    clean = plant.base_texture()
    v_big = residue_views(plant, _texture(task, plant, big), clean, ["front", "side"])
    v_one = residue_views(plant, _texture(task, plant, one), clean, ["front", "side"])
    for a, b in zip(v_one, v_big):
        assert a.pixels <= 3 < b.pixels
        assert a.max_delta < b.max_delta  # a cell smaller than a pixel only tints it


def test_the_crop_counts_the_centre_of_the_image_only(board):
    task, plant, _ = board
    field = _blob(task, radius=0.08, at=(0.0, 0.0))
    shown, clean = _texture(task, plant, field), plant.base_texture()
    full = residue_views(plant, shown, clean, ["front"])[0]
    small = residue_views(plant, shown, clean, ["front"], crop=(6, 6))[0]
    whole = residue_views(plant, shown, clean, ["front"], crop=(96, 96))[0]
    assert small.pixels == full.pixels and small.in_crop <= 36 and small.in_crop < full.pixels
    assert whole.in_crop == full.pixels


def test_dirty_mask_rebuilds_the_grid_from_the_cells_left(board):
    task, _, _ = board
    field = _blob(task, radius=0.03, at=(0.05, -0.1))
    mask = dirty_mask(field.xs, field.ys, np.round(field.dirty_points(), 4), field.cell_size)
    np.testing.assert_array_equal(mask, field.dirty)
    assert not dirty_mask(field.xs, field.ys, [], field.cell_size).any()


def test_a_run_log_gives_the_views_of_its_end(board):
    task, plant, q0 = board
    field = _blob(task, radius=0.02, at=(-0.05, 0.1))
    log = SimpleNamespace(q=np.asarray([q0 + 0.1, q0]), meta={
        "task": "whiteboard", "robot": "iiwa14", "layout": layout_to_json(field.shapes),
        "cells_left_xy": np.round(field.dirty_points(), 4).tolist()})
    views, again = log_residue_views(log, ["front", "side"], plant, crop=(84, 84))
    assert again is plant
    plant.reset(q0)
    live = residue_views(plant, _texture(task, plant, field), plant.base_texture(), ["front", "side"], crop=(84, 84))
    assert views == live and all(v.pixels > 0 for v in views)
    # nothing left: nothing to see
    log.meta["cells_left_xy"] = []
    assert not seen(log_residue_views(log, ["front", "side"], plant)[0])


def test_trial_records_count_the_failures_no_camera_showed():
    views = [{"camera": "wrist", "pixels": 5, "max_delta": 200, "in_crop": 0},
             {"camera": "side", "pixels": 3, "max_delta": 150, "in_crop": 2}]
    log = SimpleNamespace(meta={"residue_views": views, "time_budget": 1.0}, n_samples=2,
                          stains_remaining=np.array([9, 4]), events=[], time=np.array([0.0, 1.0]))
    assert residue_pixels(log) == 2  # the most pixels inside a crop
    log.meta["residue_views"] = [dict(v, in_crop=0) for v in views]
    assert residue_pixels(log) == 0
    assert residue_pixels(SimpleNamespace(meta={}, n_samples=2)) is None
    rec = SimpleNamespace
    trials = [rec(success=True, cells_left=0, residue_px=None), rec(success=False, cells_left=4, residue_px=0),
              rec(success=False, cells_left=60, residue_px=31), rec(success=False, cells_left=0, residue_px=None)]
    assert residue_unseen(trials) == 1  # the last failed by an unsafe event, clean: nothing to show
    assert residue_unseen(trials + [rec(success=False, cells_left=3, residue_px=None)]) is None


def test_the_report_counts_them_from_the_trial_records(tmp_path):
    import json

    from scp_wbc.eval.report import residue_stats

    recs = [{"success": True, "residue_px": None}, {"success": False, "residue_px": 0},
            {"success": False, "residue_px": 7}, {"success": False, "residue_px": 31},
            {"success": False}]  # an older record: not counted
    (tmp_path / "trials.jsonl").write_text("\n".join(json.dumps(r) for r in recs) + "\n{broken\n")
    assert residue_stats(tmp_path) == (1, 3, 7.0)
    assert residue_stats(tmp_path / "none") == (0, 0, None)


def test_intent_shift_compares_two_image_sets_under_the_same_noise():
    from scp_wbc.eval.residue import intent_shift

    class Looks:  # intents 1 mm per unit of mean brightness, plus noise fixed by the seed
        def predict(self, obs, seed=None):
            noise = np.random.default_rng(seed).normal(size=(16, 3))
            return SimpleNamespace(positions=noise + 1e-3 * float(obs["images"]["side"].mean()) * np.ones((16, 3)))

    hist = {"tool_pos": np.zeros((2, 3))}
    dark, bright = {"side": np.zeros((2, 4, 4, 3), np.uint8)}, {"side": np.full((2, 4, 4, 3), 10, np.uint8)}
    assert intent_shift(Looks(), hist, dark, dark) == 0.0  # same images, same seeds: no shift
    assert intent_shift(Looks(), hist, bright, dark, seeds=(0, 5)) == pytest.approx(0.01 * np.sqrt(3))


def test_the_evaluation_record_carries_the_count():
    from scp_wbc.eval.commands import results_record
    from scp_wbc.eval.metrics import TrialMetrics, aggregate

    def trial(success, left, px):
        return TrialMetrics(success=success, wipe_times=None, clean_time=None, sae_pos_mm=1.0, sae_pos_max_mm=1.0,
                            sae_ori_deg=1.0, sae_ori_max_deg=1.0, peak_acc=1.0, mean_acc=1.0, curvature_mean=1.0,
                            curvature_p95=1.0, contact_loss=0.0, peak_force=1.0, unsafe_events=0,
                            cells_initial=100, cells_left=left, failure="" if success else "stalled_off_surface",
                            residue_px=px)

    summary = aggregate([[trial(True, 0, None), trial(False, 3, 0)], [trial(False, 9, 0), trial(False, 50, 40)]])
    assert summary["residue_unseen"] == 2
    assert results_record("whiteboard", "iiwa14", "scp", summary, 0, {})["residue_unseen"] == 2
