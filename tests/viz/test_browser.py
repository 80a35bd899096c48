"""The Meshcat scene in a real browser: headless Chromium draws the robot, the surface and stains.

Each test renders a scene with a known camera and background colour, takes a screenshot and
checks pixels where the robot and the surface must appear (their projected positions) against
the background, with control screenshots where the part is hidden.
"""

from __future__ import annotations

import numpy as np
import pytest

from scp_wbc.robot import load_robot
from scp_wbc.robot.ik import approach_configuration
from scp_wbc.sim.task import load_task
from scp_wbc.sim.tools import mount_tool
from scp_wbc.viz.replay import ReplayRecorder
from scp_wbc.viz.scene import scene_for_task

from .conftest import project, screenshot

TOP_BAR = 24  # rows covered by meshcat's "Open Controls" button


def differs(img: np.ndarray, color, tol: float = 40.0) -> np.ndarray:
    """(H, W) bool: pixel farther than ``tol`` (sum of |RGB| in 0..255) from ``color`` (0..1)."""
    ref = np.asarray(color, float) * 255
    return np.abs(img.astype(float) - ref).sum(axis=-1) > tol


def sample(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Pixels (k, 3) at (column, row) positions, clipped to the image."""
    h, w = img.shape[:2]
    c = np.clip(np.round(uv[:, 0]).astype(int), 0, w - 1)
    r = np.clip(np.round(uv[:, 1]).astype(int), TOP_BAR, h - 1)
    return img[r, c]


def surface_samples(surface, k: int = 7, shrink: float = 0.8) -> np.ndarray:
    a, b = surface.size
    xs = np.linspace(-a / 2 * shrink, a / 2 * shrink, k)
    ys = np.linspace(-b / 2 * shrink, b / 2 * shrink, k)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    return np.asarray(surface.point(X.ravel(), Y.ravel())).reshape(-1, 3)


def robot_samples(robot, q) -> np.ndarray:
    """World points on the robot's links: joint origins 2..n (inside the link bodies)."""
    import pinocchio as pin

    pin.forwardKinematics(robot.model, robot.data, q)
    return np.array([robot.data.oMi[j].translation for j in range(2, robot.model.njoints)])


@pytest.fixture(scope="module")
def iiwa_whiteboard():
    robot = load_robot("iiwa14")
    task = load_task("whiteboard")
    mount_tool(robot, task.tool)
    q = approach_configuration(robot, task)
    return robot, task, q


def test_static_html_shows_robot_and_surface(chromium, tmp_path, iiwa_whiteboard):
    robot, task, q = iiwa_whiteboard
    with scene_for_task(robot, task, q=q) as scene:
        bg = scene.style.background
        eye, target = scene.camera
        (tmp_path / "full.html").write_text(scene.static_html())
        for part in ("robot", "tool", "tool_frame"):
            scene.set_visible(part, False)
        (tmp_path / "no_robot.html").write_text(scene.static_html())
        scene.set_visible("surface", False)
        (tmp_path / "empty.html").write_text(scene.static_html())
        surface = scene.surface
    full = screenshot(chromium, (tmp_path / "full.html").as_uri(), tmp_path, "full")
    no_robot = screenshot(chromium, (tmp_path / "no_robot.html").as_uri(), tmp_path, "no_robot")
    empty = screenshot(chromium, (tmp_path / "empty.html").as_uri(), tmp_path, "empty")
    assert full.shape == (600, 800, 3)

    # control: with everything hidden only the background is left
    assert differs(empty[TOP_BAR:], bg).mean() < 0.005

    # the surface: pixels at its projected sample points differ from the background
    uv = project(surface_samples(surface), eye, target)
    assert np.all((uv[:, 0] > 0) & (uv[:, 0] < 800) & (uv[:, 1] > TOP_BAR) & (uv[:, 1] < 600))
    on_surface = differs(sample(no_robot, uv)[None], bg)[0]
    assert on_surface.mean() > 0.95
    assert not differs(sample(empty, uv)[None], bg)[0].any()

    # the robot: its links cover their projected joint origins, and vanish when hidden
    uv = project(robot_samples(robot, q), eye, target)
    robot_px = sample(full, uv)
    assert differs(robot_px[None], bg)[0].mean() >= 0.8
    changed = np.abs(robot_px.astype(int) - sample(no_robot, uv).astype(int)).sum(axis=-1) > 40
    assert changed.mean() >= 0.8
    # KUKA orange is drawn only when the robot is shown
    orange = lambda im: ((im[..., 0] > 170) & (im[..., 1] > 60) & (im[..., 1] < 150) & (im[..., 2] < 80)).sum()  # noqa: E731
    assert orange(full) > 1000
    assert orange(no_robot) == 0


def test_live_server_page_shows_robot_and_surface(chromium, tmp_path):
    robot = load_robot("panda")
    task = load_task("windscreen")
    mount_tool(robot, task.tool)
    with scene_for_task(robot, task) as scene:
        eye, target = scene.camera
        bg = scene.style.background
        img = screenshot(chromium, scene.url, tmp_path, "live", budget_ms=5000)
        surface = scene.surface
    assert differs(sample(img, project(surface_samples(surface), eye, target))[None], bg)[0].mean() > 0.9
    assert differs(sample(img, project(robot_samples(robot, robot.q_home), eye, target))[None], bg)[0].mean() >= 0.8


def test_replay_html_wipes_stains(chromium, tmp_path, iiwa_whiteboard):
    from scp_wbc.sim.stains import StainField, StainShape

    robot, task, q = iiwa_whiteboard
    surface = task.make_surface(robot.base_pose)
    blob = StainShape(kind="blob", points=[(0.08, -0.15)], radii=(0.05, 0.04))
    field = StainField([blob], surface.size, cell_size=0.005)
    assert field.n_initial > 50
    with scene_for_task(robot, task, q=q, stains=field) as scene:
        bg = scene.style.background
        stain = scene.style.stain
        rec = ReplayRecorder(scene, fps=20)
        for k in range(20):  # wipe the blob away over one second
            dirty = field.initial.copy()
            dirty[: int(len(field.xs) * (k + 1) / 20)] = False
            rec.record(k / 20, q, dirty=dirty)
        rec.export_html(tmp_path / "start.html", play=False)
        rec.export_html(tmp_path / "replay.html", play=True)
    blue = lambda im: (np.abs(im.astype(float) - np.asarray(stain) * 255).sum(axis=-1) < 60).sum()  # noqa: E731
    start = screenshot(chromium, (tmp_path / "start.html").as_uri(), tmp_path, "start")
    end = screenshot(chromium, (tmp_path / "replay.html").as_uri(), tmp_path, "end", budget_ms=6000)
    assert blue(start) > 200  # the stain is drawn at the first frame
    assert blue(end) < 0.1 * blue(start)  # and gone at the end of the replay
    assert differs(end[TOP_BAR:], bg).mean() > 0.05  # the rest of the scene is still there
