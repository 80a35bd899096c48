"""Whole-body control: task-space QP (Pinocchio + ProxSuite), limits, force estimation, impedance.

One tick, at 1 kHz::

    ctrl = WholeBodyController(robot, task.controller, dt=1e-3)    # ControllerConfig from the task file
    ctrl.reset(q0)
    tau, status = ctrl.update(q, dq, tau_measured,
                              Reference(pose=T_ref, twist=v_ref, accel=a_ref, force_normal=10.0),
                              ContactFrame(point=p_c, normal=n, active=True))

The QP is over the joint accelerations ``qdd``: tasks (``tasks/``) add least-squares rows, limits
(``limits/``) add bounds, and ``tau = M qdd + h - J^T n f_cmd - J^T F_t (+ D dq)``, ``F_t`` the
observer's tangential force at the tool (sliding friction; ``force.friction_compensation``). The
normal force is not a QP objective: :class:`~scp_wbc.control.tasks.ContactForceTask` turns the
reference and the momentum-observer estimate into a force command ``f_cmd`` (feed-forward + PI,
leaky integral) and the frame task keeps only damping along the normal while it is active.
"""

from scp_wbc.control.config import CONTROLLER_DEFAULTS, ControllerConfig, defaults_options
from scp_wbc.control.controller import ControlStatus, WholeBodyController
from scp_wbc.control.estimation import MomentumObserver
from scp_wbc.control.impedance import CartesianImpedance
from scp_wbc.control.reference import ContactFrame, Reference, surface_rotation
from scp_wbc.control.state import RobotState

__all__ = ["ControllerConfig", "CONTROLLER_DEFAULTS", "defaults_options", "WholeBodyController", "ControlStatus",
           "MomentumObserver", "CartesianImpedance", "Reference", "ContactFrame", "surface_rotation", "RobotState"]
