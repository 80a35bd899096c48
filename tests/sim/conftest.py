"""Shared helpers for the plant tests: a small damped least-squares IK and a pressing law."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pinocchio as pin
import pytest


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


def press(plant, target: np.ndarray, force: float, seconds: float, kp=(800.0, 60.0),
          joint_damping: float = 3.0) -> list:
    """Hold ``target`` tangentially and in orientation, push along the tool z with ``force`` N.

    Joint torque = g(q) + J^T (wrench) - D dq from the controller-side (pinocchio) model.
    Returns the ContactState after every 10 ms.
    """
    robot = plant.robot
    out = []
    n_hat = -target[:3, 2]
    for k in range(int(seconds / plant.dt)):
        q, dq = plant.q, plant.dq
        T = robot.frame_pose(q)
        J = robot.frame_jacobian(q)
        v = J @ dq
        e_p = target[:3, 3] - T[:3, 3]
        e_p -= (e_p @ n_hat) * n_hat  # no position control along the normal
        e_r = pin.log3(target[:3, :3] @ T[:3, :3].T)
        f = kp[0] * e_p - 2 * np.sqrt(kp[0] * 3.0) * (v[:3] - (v[:3] @ n_hat) * n_hat) - 20.0 * (v[:3] @ n_hat) * n_hat
        f += -force * n_hat
        m = kp[1] * e_r - 2 * np.sqrt(kp[1] * 0.05) * v[3:]
        tau = robot.gravity(q) + J.T @ np.concatenate([f, m]) - joint_damping * dq
        plant.step(tau)
        if k % 10 == 0:
            out.append(plant.contact())
    return out


@pytest.fixture(scope="module")
def iiwa():
    from scp_wbc.robot import load_robot

    return load_robot("iiwa14")
