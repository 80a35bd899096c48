"""Meshcat scene contents, stain tiles, replay animation and the decimated live view."""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
import pytest

from scp_wbc.robot import load_robot
from scp_wbc.sim.stains import StainField, StainShape
from scp_wbc.sim.task import load_task
from scp_wbc.sim.tools import mount_tool
from scp_wbc.viz.live import LiveView
from scp_wbc.viz.replay import ReplayRecorder, replay_log
from scp_wbc.viz.scene import MeshcatScene, StainTiles, robot_visual_model, scene_for_task


@pytest.fixture(scope="module")
def setup():
    robot = load_robot("iiwa14")
    task = load_task("whiteboard")
    mount_tool(robot, task.tool)
    surface = task.make_surface(robot.base_pose)
    field = StainField([StainShape(kind="blob", points=[(0.05, -0.1)], radii=(0.03, 0.02))],
                       surface.size, cell_size=0.005)
    scene = scene_for_task(robot, task, stains=field)
    yield robot, task, surface, field, scene
    scene.close()


def test_scene_places_tool_and_links_like_pinocchio(setup):
    robot, _, _, _, scene = setup
    q = robot.q_home + 0.1
    T = scene.geometry_transforms(q)
    np.testing.assert_allclose(T["scp/tool_frame"], robot.frame_pose(q), atol=1e-12)
    np.testing.assert_allclose(T["scp/tool"], robot.frame_pose(q, robot.flange_frame), atol=1e-12)
    pin.forwardKinematics(robot.model, robot.data, q)
    visuals = scene.visual_model.geometryObjects
    assert len(visuals) >= robot.n
    for g in visuals:
        M = (robot.data.oMi[g.parentJoint] * g.placement).homogeneous if g.parentJoint else g.placement.homogeneous
        node = f"scp/robot/visuals/{g.name}"
        np.testing.assert_allclose(T[node][:3, 3], M[:3, 3], atol=1e-12)


def test_visual_model_follows_the_base_pose(tmp_path):
    from scp_wbc.paths import robots_dir

    yaml = tmp_path / "moved.yaml"
    yaml.write_text(f"urdf: {robots_dir() / 'iiwa14' / 'iiwa14.urdf'}\nflange_frame: flange\n"
                    "base: {xyz: [0.4, 0.2, 0.1], rpy_deg: [0, 0, 45]}\n")
    moved, ref = load_robot(yaml), load_robot("iiwa14")
    gm, gr = robot_visual_model(moved), robot_visual_model(ref)
    data_m, data_r = pin.GeometryData(gm), pin.GeometryData(gr)
    q = np.full(7, 0.3)
    pin.forwardKinematics(moved.model, moved.data, q)
    pin.forwardKinematics(ref.model, ref.data, q)
    pin.updateGeometryPlacements(moved.model, moved.data, gm, data_m)
    pin.updateGeometryPlacements(ref.model, ref.data, gr, data_r)
    B = moved.base_pose
    for k in range(len(gm.geometryObjects)):  # every visual, base link included, moves with the base
        np.testing.assert_allclose(data_m.oMg[k].homogeneous, B @ data_r.oMg[k].homogeneous, atol=1e-12)


def test_stain_tiles_sit_on_the_surface_and_hide_when_clean(setup):
    _, _, surface, field, _ = setup
    tiles = StainTiles(surface, field.xs, field.ys, field.initial, field.cell_size, tile=2, lift=0.002)
    assert len(tiles.keys) > 5
    v, f = tiles.mesh(0)
    _, _, dist = surface.project(v)
    np.testing.assert_allclose(dist, 0.002, atol=1e-9)
    assert f.max() < len(v)
    assert tiles.visibility(field.initial).all()
    dirty = field.initial.copy()
    i, j = tiles.keys[0]
    dirty[2 * i:2 * i + 2, 2 * j:2 * j + 2] = False
    vis = tiles.visibility(dirty)
    assert not vis[0] and vis[1:].all()
    dirty[2 * i, 2 * j] = field.initial[2 * i, 2 * j]  # one dirty cell keeps its tile shown
    assert tiles.visibility(dirty)[0] == bool(field.initial[2 * i, 2 * j])


def test_update_stains_reports_changed_tiles(setup):
    _, _, _, field, scene = setup
    scene.update_stains(field.initial)
    n = len(scene.stains.keys)
    assert scene.update_stains(np.zeros_like(field.initial)) == n
    assert scene.update_stains(np.zeros_like(field.initial)) == 0
    assert scene.update_stains(field.initial) == n


def test_replay_animation_tracks_robot_stains_and_overlays(setup, tmp_path):
    robot, _, surface, field, scene = setup
    rec = ReplayRecorder(scene, fps=10)
    kept = 0
    for k in range(40):  # 40 samples at 40 Hz -> 10 kept at 10 fps
        t = k / 40
        dirty = field.initial.copy() if k < 20 else np.zeros_like(field.initial)
        intents = surface.sample(4, np.random.default_rng(k))[0] if k % 10 == 0 else None
        kept += rec.record(t, robot.q_home + 0.01 * k, dirty=dirty, intents=intents, force=[0, 0, 5.0 + k])
    assert kept == len(rec) == 10
    assert len(rec.versions["intents"]) == 4
    lowered = {a["path"]: a["clip"] for a in rec.animation().lower()}
    tool = lowered["/meshcat/scp/tool"]
    assert len(next(t for t in tool["tracks"] if t["name"] == ".position")["keys"]) == 10
    tile_tracks = [c for p, c in lowered.items() if p.startswith("/meshcat/scp/stains/")]
    assert len(tile_tracks) == len(scene.stains.keys)
    vis = [k["value"] for k in tile_tracks[0]["tracks"][0]["keys"]]
    assert vis[0] is True and vis[-1] is False
    intent_clips = [c for p, c in lowered.items() if "/replay/intents/" in p]
    assert len(intent_clips) == 4
    out = rec.export_html(tmp_path / "r.html")
    assert out.stat().st_size > 100_000 and out.read_text().lstrip().lower().startswith("<!doctype html>")


def test_replay_log_and_bad_input(setup, tmp_path):
    robot, _, _, _, scene = setup
    q = np.tile(robot.q_home, (5, 1))
    out = replay_log(scene, np.arange(5) / 30, q, tmp_path / "log.html")
    assert out.is_file()
    with pytest.raises(ValueError, match="q must be"):
        replay_log(scene, np.arange(4), q, tmp_path / "bad.html")
    with pytest.raises(ValueError, match="fps"):
        ReplayRecorder(scene, fps=0)
    with pytest.raises(ValueError, match="nothing recorded"):
        ReplayRecorder(scene).animation()


class _FakeScene:
    """Counts draws; ``delay`` s per draw."""

    def __init__(self, robot, delay=0.0):
        self.robot = robot
        self.delay = delay
        self.q = []

    def show_robot(self, q):
        time.sleep(self.delay)
        self.q.append(np.array(q))

    def update_stains(self, dirty):
        pass

    def set_intents(self, p):
        pass

    set_mapped = set_path = set_intents

    def set_force(self, origin, force):
        pass


def test_live_view_decimates_and_never_queues_more_than_one_state():
    robot = load_robot("iiwa14")
    fake = _FakeScene(robot, delay=0.002)
    live = LiveView(fake, every=10)
    queued = sum(live.tick(robot.q_home + 1e-3 * k, force=[0, 0, 1.0]) for k in range(1, 201))
    live.close()
    assert queued == live.stats.due == 20
    assert live.stats.sent + live.stats.dropped == 20
    assert live.stats.sent == len(fake.q) >= 1
    # the last offered state is the last one drawn (newest wins)
    np.testing.assert_allclose(fake.q[-1], robot.q_home + 0.2)


def test_inline_live_view_skips_after_a_slow_update():
    robot = load_robot("iiwa14")
    fake = _FakeScene(robot, delay=0.005)  # 5 ms per draw, budget every*dt = 2 ms
    live = LiveView(fake, every=2, threaded=False, dt=1e-3)
    for k in range(40):
        live.tick(robot.q_home)
    assert live.stats.due == 20
    assert live.stats.dropped > 0 and live.stats.sent < 20
    with pytest.raises(ValueError, match="every"):
        LiveView(fake, every=0)


def test_set_stains_needs_a_surface(setup):
    robot, _, _, field, _ = setup
    scene = MeshcatScene(robot, visualizer=setup[4].vis)
    scene.surface = None
    with pytest.raises(ValueError, match="surface"):
        scene.set_stains(field)


def test_replay_of_a_run_log_removes_stains_where_the_tool_passed(setup, tmp_path):
    from scp_wbc.eval.log import RunLog
    from scp_wbc.viz.replay import replay_run_log, stain_removal_times

    robot, _, surface, _, scene = setup
    field = StainField([StainShape(kind="blob", points=[(0.05, -0.1)], radii=(0.03, 0.02))],
                       surface.size, cell_size=0.005)
    T = 60
    t = np.arange(T) / 30
    xs = np.linspace(0.0, 0.1, T)  # the tool sweeps along local x over the blob
    tool_pos = np.asarray(surface.point(xs, np.full(T, -0.1))).reshape(T, 3)
    field.removed_by[field.initial] = 0
    field.dirty[:] = False
    n = robot.n
    log = RunLog(time=t, q=np.tile(robot.q_home, (T, 1)), dq=np.zeros((T, n)), tau=np.zeros((T, n)),
                 tool_pos=tool_pos, tool_quat=np.tile([0.0, 1.0, 0.0, 0.0], (T, 1)), force_est=np.full(T, 8.0),
                 force_gt=np.full(T, 8.0), in_contact=np.ones(T, bool), contact_cmd=np.ones(T, bool),
                 stroke_id=np.zeros(T, int), stains_remaining=np.zeros(T, int), surface_distance=np.zeros(T),
                 ori_error=np.zeros(T))
    times = stain_removal_times(field, surface, t, tool_pos, log.stroke_id)
    ii, jj = np.nonzero(field.initial)
    assert np.all(np.isfinite(times[ii, jj])) and np.all(np.isinf(times[~field.initial]))
    order = np.argsort(field.xs[ii])
    assert np.corrcoef(field.xs[ii][order], times[ii, jj][order])[0, 1] > 0.95  # wiped in sweep order
    out = replay_run_log(scene, log, tmp_path / "run.html", stains=field)
    assert out.is_file() and out.stat().st_size > 100_000
