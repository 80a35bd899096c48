"""Cameras as in the paper: one eye-in-hand camera ("wrist") and two fixed ones ("front",
"side"). MuJoCo cameras look along their -z axis with +y up; RGB images are rendered offscreen
by :meth:`scp_wbc.sim.plant.Plant.render` (EGL, shadows off)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from scp_wbc.quaternion import quat_from_matrix
from scp_wbc.sim.surfaces import Surface

CAMERA_NAMES = ("wrist", "front", "side")

#: Placement of the fixed cameras in datasets and checkpoints written before it was recorded.
LEGACY_PLACEMENT = {"fovy_deg": 55.0, "framing": 1.1}


def camera_placement(task) -> dict[str, float]:
    """What fixes the fixed cameras' view of a task besides its surface: ``fovy_deg``, ``framing``."""
    return {"fovy_deg": float(task.cameras.fovy_deg), "framing": float(task.cameras.framing)}


def placement_mismatch(recorded: dict | None, task) -> list[str]:
    """The placement keys in which ``task`` renders other views than ``recorded`` (the placement
    of a policy's training images; keys it lacks, as in checkpoints from before it was recorded,
    are :data:`LEGACY_PLACEMENT`'s), each as ``"cameras.key: recorded -> task"``."""
    rec = {**LEGACY_PLACEMENT, **(recorded or {})}
    now = camera_placement(task)
    return [f"cameras.{k}: {rec[k]:g} -> {now[k]:g}" for k in now if abs(float(rec[k]) - now[k]) > 1e-9]


def look_at_quat(pos: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """MuJoCo camera quaternion (w,x,y,z) looking from ``pos`` at ``target`` (camera -z forward, +y up)."""
    fwd = np.asarray(target, float) - np.asarray(pos, float)
    fwd /= np.linalg.norm(fwd)
    up = np.asarray(up, float)
    if abs(fwd @ up) > 0.99:
        up = np.array([1.0, 0.0, 0.0])
    x = np.cross(fwd, up)
    x /= np.linalg.norm(x)
    y = np.cross(x, fwd)
    R = np.stack([x, y, -fwd], axis=1)
    return quat_from_matrix(R)


def add_cameras(spec: mujoco.MjSpec, flange: mujoco.MjsBody, surface: Surface, task) -> None:
    """Add the wrist camera (on the flange body) and the fixed ``front`` and ``side`` cameras,
    placed from the surface's centre, normal and size."""
    fovy = task.cameras.fovy_deg
    tool = task.tool
    # wrist: on the flange, beside the handle, looking along the tool towards the contact point
    wrist_pos = np.array([0.0, -0.11, 0.02])
    target = np.array([0.0, 0.03, tool.length + 0.10])
    flange.add_camera(name="wrist", pos=wrist_pos, quat=look_at_quat(wrist_pos, target, up=(1.0, 0.0, 0.0)),
                      fovy=fovy + 20.0)
    c = surface.point(0.0, 0.0)
    n = surface.normal(0.0, 0.0)
    a, b = surface.size
    dist = task.cameras.framing * max(a, b) / np.tan(np.radians(fovy) / 2)
    # front: over the robot's shoulder, facing the surface's free side
    front_dir = 0.6 * n + np.array([-0.3, 0.55, 0.5])
    front_dir /= np.linalg.norm(front_dir)
    front_pos = c + dist * front_dir
    spec.worldbody.add_camera(name="front", pos=front_pos, quat=look_at_quat(front_pos, c + [0, 0, 0.05]), fovy=fovy)
    side_dir = 0.45 * n + np.array([0.0, -1.0, 0.35])
    side_dir /= np.linalg.norm(side_dir)
    side_pos = c + dist * side_dir
    spec.worldbody.add_camera(name="side", pos=side_pos, quat=look_at_quat(side_pos, c + [-0.1, 0, 0.05]), fovy=fovy)


@dataclass
class CameraView:
    """How one camera sees the surface (at one robot configuration).

    ``surface_fraction``: share of the image's pixels that show the surface (the arm and the tool
    hide part of it); ``px_per_cell``: median width in pixels of a stain cell over the surface
    points inside the image (``nan`` when none is), by projecting the cell's corners.
    """

    camera: str
    image_size: tuple[int, int]
    surface_px: int
    surface_fraction: float
    px_per_cell: float


def _project(model, data, cam: int, points: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N, 2) (column, row) of world points (N, 3) and whether each is in front."""
    h, w = size
    R = data.cam_xmat[cam].reshape(3, 3)
    pc = (points - data.cam_xpos[cam]) @ R
    depth = -pc[:, 2]
    f = 0.5 * h / np.tan(np.radians(model.cam_fovy[cam]) / 2)
    d = np.where(depth > 1e-6, depth, np.nan)
    return np.stack([0.5 * w + f * pc[:, 0] / d, 0.5 * h - f * pc[:, 1] / d], axis=1), depth > 1e-6


def camera_views(plant, q: np.ndarray, cell_size: float, grid: int = 15) -> list[CameraView]:
    """The view of the surface from each of ``plant``'s cameras with the robot at ``q`` (rad).

    The surface is painted a marker colour and the pixels that change are counted (the
    texture it showed is restored afterwards); the cell width is measured on a ``grid`` x ``grid``
    set of surface points. ``cell_size``: stain cell side (m).
    """
    plant.reset(np.asarray(q, float))
    shown = _surface_pixels(plant)
    a, b = plant.surface.size
    xs, ys = np.meshgrid(np.linspace(-0.45 * a, 0.45 * a, grid), np.linspace(-0.45 * b, 0.45 * b, grid))
    xs, ys = xs.ravel(), ys.ravel()
    hc = 0.5 * cell_size
    corners = [plant.surface.point(xs + dx, ys + dy) for dx, dy in ((-hc, -hc), (hc, -hc), (hc, hc), (-hc, hc))]
    out = []
    for c in plant.camera_names:
        h, w = shown[c].shape
        n = int(shown[c].sum())
        cam = mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_CAMERA, c)
        proj = [_project(plant.model, plant.data, cam, p, (h, w)) for p in corners]
        uv = np.stack([p[0] for p in proj], axis=1)                      # (N, 4, 2)
        front = np.all([p[1] for p in proj], axis=0)
        inside = front & np.all((uv[..., 0] >= 0) & (uv[..., 0] < w) & (uv[..., 1] >= 0) & (uv[..., 1] < h), axis=1)
        x, y = uv[..., 0], uv[..., 1]
        area = 0.5 * np.abs((x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y).sum(axis=1))
        width = float(np.median(np.sqrt(area[inside]))) if inside.any() else float("nan")
        out.append(CameraView(c, (h, w), n, n / float(h * w), width))
    return out


def _surface_pixels(plant) -> dict[str, np.ndarray]:
    """Per camera, the (H, W) mask of pixels that show the surface: those that change when the
    surface texture is painted a marker colour (the texture is restored afterwards)."""
    base = plant.stain_texture()
    marker = np.empty_like(base)
    marker[...] = (255, 0, 255)
    before = {c: plant.render(c).astype(np.int16) for c in plant.camera_names}
    plant.set_stain_texture(marker)
    try:
        after = {c: plant.render(c).astype(np.int16) for c in plant.camera_names}
    finally:
        plant.set_stain_texture(base)
    return {c: np.abs(after[c] - before[c]).sum(-1) > 60 for c in plant.camera_names}


def _robot_geoms(plant) -> np.ndarray:
    """Ids of the geoms of the arm, its flange and the tool (every body below the robot's)."""
    m = plant.model
    own = {m.body(b).id for b in plant.info.robot_bodies if b}
    below = np.zeros(m.nbody, bool)
    for b in range(1, m.nbody):                      # MuJoCo numbers a parent before its children
        below[b] = b in own or below[m.body_parentid[b]]
    return np.flatnonzero(below[m.geom_bodyid])


def surface_visibility(plant, qs: np.ndarray) -> dict[str, np.ndarray]:
    """Share of the surface each fixed or wrist camera sees past the arm and the tool, per robot
    configuration.

    For each row of ``qs`` (K, n) rad, a camera's value is the number of its pixels that show the
    surface with the robot drawn, over the number that show it with the robot's geoms hidden (1 =
    nothing hidden; the wrist camera always loses the part its own tool covers; ``nan`` where the
    surface is out of the camera's view even without the robot). The model is restored; the
    plant is left reset at the last configuration. Returns {camera: (K,) array in [0, 1]}.
    """
    m = plant.model
    geoms = _robot_geoms(plant)
    rgba, matid = m.geom_rgba.copy(), m.geom_matid.copy()
    out: dict[str, list[float]] = {c: [] for c in plant.camera_names}
    try:
        for q in np.atleast_2d(np.asarray(qs, float)):
            plant.reset(q)
            seen = _surface_pixels(plant)
            m.geom_rgba[geoms, 3] = 0.0               # alpha 0: MuJoCo does not draw the geom
            m.geom_matid[geoms] = -1
            whole = _surface_pixels(plant)
            m.geom_rgba[:], m.geom_matid[:] = rgba, matid
            for c in out:
                n = int(whole[c].sum())
                out[c].append(float((seen[c] & whole[c]).sum()) / n if n else float("nan"))
    finally:
        m.geom_rgba[:], m.geom_matid[:] = rgba, matid
    return {c: np.asarray(v) for c, v in out.items()}
