"""Helpers for the plant tests: a small damped least-squares IK and a pressing law."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pinocchio as pin

from scp_wbc.sim.contact import press_torque


def ik(robot, target: np.ndarray, q0: np.ndarray, iters: int = 300) -> np.ndarray:
    """Tool pose ``target`` (4x4 world) -> configuration, damped least squares from ``q0``."""
    q = np.array(q0, float)
    for _ in range(iters):
        T = robot.frame_pose(q)
        err = np.concatenate([target[:3, 3] - T[:3, 3], pin.log3(target[:3, :3] @ T[:3, :3].T)])
        if np.linalg.norm(err) < 1e-10:
            break
        J = robot.frame_jacobian(q)
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), err)
        q = np.clip(q + dq, robot.q_min, robot.q_max)
    return q


def tool_target_on_surface(surface, x: float, y: float, height: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """Tool pose at local (x, y) + ``height`` along the normal, tool z = -n."""
    F = surface.frame(x, y)
    R = np.stack([F[:, 0], -F[:, 1], -F[:, 2]], axis=1)  # right-handed with z = -n
    c, s = np.cos(yaw), np.sin(yaw)
    R = R @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = surface.point(x, y) + height * surface.normal(x, y)
    return T


def press(plant, target: np.ndarray, force: float, seconds: float) -> list:
    """Hold ``target`` tangentially and in orientation, push along the tool z with ``force`` N.

    Returns the ContactState after every 10 ms.
    """
    out = []
    for k in range(int(seconds / plant.dt)):
        plant.step(press_torque(plant.robot, plant.q, plant.dq, target, force))
        if k % 10 == 0:
            out.append(plant.contact())
    return out
