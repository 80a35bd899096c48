"""Per-tick robot quantities shared by every task and limit (one pinocchio update per tick)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from scp_wbc.robot import RobotModel

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class RobotState:
    """Kinematics and dynamics of the arm at (q, dq), in the world frame.

    After :meth:`update`: ``M`` (n, n) joint-space inertia, ``h`` (n,) nonlinear effects
    C dq + g (N m), ``g`` gravity (N m), ``J`` (6, n) tool Jacobian (LOCAL_WORLD_ALIGNED, rows
    [v; w]), ``dJdq`` (6,) tool classical acceleration at qdd = 0, ``p`` (3,) and ``R`` (3, 3) tool
    pose, ``twist`` (6,) tool velocity ``J dq``.
    """

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.n = robot.n
        self.tool_id = robot.frame_id()
        self.q = robot.q_home.copy()
        self.dq = np.zeros(self.n)
        self.eye = np.eye(self.n)
        self.update(self.q, self.dq)

    def update(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Run pinocchio once (``computeAllTerms``) and read the tool quantities."""
        model, data = self.model, self.data
        self.q = q
        self.dq = dq
        pin.computeAllTerms(model, data, q, dq)
        oMf = pin.updateFramePlacement(model, data, self.tool_id)
        self.p = oMf.translation
        self.R = oMf.rotation
        self.J = pin.getFrameJacobian(model, data, self.tool_id, _LWA)
        self.dJdq = pin.getFrameClassicalAcceleration(model, data, self.tool_id, _LWA).vector
        self.M = data.M
        self.h = data.nle
        self.g = data.g
        self.twist = self.J @ dq

    def pose(self) -> np.ndarray:
        """(4, 4) world <- tool."""
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.p
        return T
