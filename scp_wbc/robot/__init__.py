"""Robot models: URDF -> Pinocchio, limits, tool frame (see :func:`load_robot`)."""

from scp_wbc.robot.model import RobotConfigError, RobotModel, load_robot
from scp_wbc.robot.urdf import UrdfError

__all__ = ["RobotModel", "load_robot", "RobotConfigError", "UrdfError"]
