"""Whole-body control: task-space QP (Pinocchio + ProxSuite), limits, force estimation, impedance."""

from scp_wbc.control.config import ControllerConfig
from scp_wbc.control.controller import ControlStatus, WholeBodyController
from scp_wbc.control.estimation import MomentumObserver
from scp_wbc.control.impedance import CartesianImpedance
from scp_wbc.control.reference import ContactFrame, Reference, surface_rotation
from scp_wbc.control.state import RobotState

__all__ = ["ControllerConfig", "WholeBodyController", "ControlStatus", "MomentumObserver", "CartesianImpedance",
           "Reference", "ContactFrame", "surface_rotation", "RobotState"]
