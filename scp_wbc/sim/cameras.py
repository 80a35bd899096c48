"""Cameras as in the paper: one eye-in-hand camera ("wrist") and two fixed ones ("front",
"side"). MuJoCo cameras look along their -z axis with +y up; RGB images are rendered offscreen
by :meth:`scp_wbc.sim.plant.Plant.render` (EGL, shadows off)."""

from __future__ import annotations

import mujoco
import numpy as np

from scp_wbc.quaternion import quat_from_matrix
from scp_wbc.sim.surfaces import Surface

CAMERA_NAMES = ("wrist", "front", "side")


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
    dist = 1.1 * max(a, b) / np.tan(np.radians(fovy) / 2)
    # front: over the robot's shoulder, facing the surface's free side
    front_dir = 0.6 * n + np.array([-0.3, 0.55, 0.5])
    front_dir /= np.linalg.norm(front_dir)
    front_pos = c + dist * front_dir
    spec.worldbody.add_camera(name="front", pos=front_pos, quat=look_at_quat(front_pos, c + [0, 0, 0.05]), fovy=fovy)
    side_dir = 0.45 * n + np.array([0.0, -1.0, 0.35])
    side_dir /= np.linalg.norm(side_dir)
    side_pos = c + dist * side_dir
    spec.worldbody.add_camera(name="side", pos=side_pos, quat=look_at_quat(side_pos, c + [-0.1, 0, 0.05]), fovy=fovy)
