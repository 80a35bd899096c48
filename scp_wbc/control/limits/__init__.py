"""Hard limits on the joint accelerations (each returns rows ``G qdd <= h``)."""

from scp_wbc.control.limits.joint_position_limit import JointPositionLimit
from scp_wbc.control.limits.joint_torque_limit import JointTorqueLimit
from scp_wbc.control.limits.joint_velocity_limit import JointVelocityLimit
from scp_wbc.control.limits.limit import Bounds, DisturbedLimit, Limit
from scp_wbc.control.limits.surface_approach_limit import SurfaceApproachLimit

__all__ = ["Limit", "DisturbedLimit", "Bounds", "JointPositionLimit", "JointVelocityLimit", "JointTorqueLimit",
           "SurfaceApproachLimit"]
