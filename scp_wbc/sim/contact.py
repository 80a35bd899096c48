"""A minimal hold-and-press torque law for touching the surface without the QP controller.

Used by the plant tests, the ``sim`` benchmark and scripted touches: the tool is held at a
target tangentially and in orientation (Cartesian PD through J^T) while pushing with a given
force along the tool z-axis; gravity is compensated with the controller's Pinocchio model.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def press_torque(robot, q: np.ndarray, dq: np.ndarray, target: np.ndarray, force: float, *,
                 kp_position: float = 800.0, kp_orientation: float = 60.0, normal_damping: float = 20.0,
                 joint_damping: float = 3.0) -> np.ndarray:
    """Joint torques (N m) = g(q) + J^T [f; m] - joint_damping dq.

    Args:
        robot: :class:`~scp_wbc.robot.RobotModel` with the tool mounted.
        q, dq: arm state (rad, rad/s).
        target: (4, 4) world tool pose; its z-axis is the push direction (towards the surface).
        force: push force N along target z; position along that axis is not controlled.
    """
    T = robot.frame_pose(q)
    J = robot.frame_jacobian(q)
    v = J @ dq
    push = target[:3, 2]
    e_p = target[:3, 3] - T[:3, 3]
    e_p -= (e_p @ push) * push
    v_t = v[:3] - (v[:3] @ push) * push
    f = kp_position * e_p - 2.0 * np.sqrt(kp_position * 3.0) * v_t - normal_damping * (v[:3] @ push) * push
    f += force * push
    e_r = pin.log3(target[:3, :3] @ T[:3, :3].T)
    m = kp_orientation * e_r - 2.0 * np.sqrt(kp_orientation * 0.05) * v[3:]
    return robot.gravity(q) + J.T @ np.concatenate([f, m]) - joint_damping * np.asarray(dq)
