"""Controller configuration: the ``controller:`` block of a task file.

Every gain is in SI units. A ``kd`` left at ``null`` is critically damped, ``2 * sqrt(kp)``.
The whole block is loaded strictly by :func:`scp_wbc.config.from_dict`, so a typo names
its file and key. :meth:`WholeBodyController.configure` applies a new block between episodes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from scp_wbc.config import ConfigError, check_range

Backend = Literal["proxsuite", "daqp", "quadprog", "osqp"]


def critically_damped(kp: float, kd: float | None) -> float:
    """``kd`` if given, else ``2 sqrt(kp)`` (unit-mass critical damping)."""
    return 2.0 * math.sqrt(kp) if kd is None else float(kd)


def _check_gains(source: str, prefix: str, obj: object, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(obj, name)
        if value is not None:
            check_range(source, f"{prefix}.{name}", value, 0.0)


@dataclass
class FrameTaskConfig:
    """Tool pose tracking (:class:`~scp_wbc.control.tasks.FrameTask`).

    ``frame: surface`` expresses the error in the contact frame (t1, t2, n): ``weight_tangential``
    applies to t1/t2, ``weight_normal`` to n; with ``frame: world`` they apply to world x/y and z.
    ``mask`` (6 booleans, [x y z rx ry rz] in the chosen frame) switches single rows off.
    ``max_linear_speed`` (m/s) and ``max_angular_speed`` (rad/s) bound the tool velocity the task
    asks for, ``v_ref - (kp / kd) e``, per block; ``null`` leaves it unbounded.
    """

    active: bool = True
    frame: Literal["world", "surface"] = "surface"
    weight_tangential: float = 1.0
    weight_normal: float = 1.0
    weight_orientation: float = 0.5
    kp_position: float = 400.0
    kd_position: float | None = None
    kp_orientation: float = 2500.0
    kd_orientation: float | None = None
    mask: list[bool] = field(default_factory=lambda: [True] * 6)
    max_linear_speed: float | None = 1.0
    max_angular_speed: float | None = 2.0

    def validate(self, source: str) -> None:
        _check_gains(source, "controller.frame", self,
                     ("weight_tangential", "weight_normal", "weight_orientation", "kp_position",
                      "kd_position", "kp_orientation", "kd_orientation"))
        for name in ("max_linear_speed", "max_angular_speed"):
            value = getattr(self, name)
            if value is not None and not value > 0.0:
                raise ConfigError(f"{source}: key 'controller.frame.{name}': expected > 0 or null, got {value}")
        if len(self.mask) != 6:
            raise ConfigError(f"{source}: key 'controller.frame.mask': expected 6 booleans, got {len(self.mask)}")


@dataclass
class NormalAlignmentConfig:
    """Tool z axis aligned with -n (:class:`~scp_wbc.control.tasks.NormalAlignmentTask`).

    ``follow_reference``: the target turns at the reference's angular velocity (and acceleration),
    so that the damping does not brake a tool that tilts with a curved surface; off, the target is
    taken as still, as every evaluation before the key was run.
    """

    active: bool = True
    weight: float = 1.0
    kp: float = 2500.0
    kd: float | None = None
    follow_reference: bool = True

    def validate(self, source: str) -> None:
        _check_gains(source, "controller.normal_alignment", self, ("weight", "kp", "kd"))


@dataclass
class ContactForceConfig:
    """Normal-force regulation (:class:`~scp_wbc.control.tasks.ContactForceTask`).

    Force command ``f = f_ref + kp (f_ref - f_est) + ki I`` (N) with the leaky integral
    ``dI/dt = (f_ref - f_est) - leak I`` clamped to ``|ki I| <= integral_limit`` N; the command is
    clamped to ``[0, max_force]``. Along the normal, the frame task keeps only damping
    ``normal_damping`` (1/s), so tangential motion stays position-controlled. Before the estimate
    first exceeds ``contact_threshold`` N the command is ``f_ref`` alone (no wind-up on approach).

    ``friction_compensation`` (0..1) is the fraction of the observer's tangential force (the
    estimated external force at the tool minus its part along the contact normal: sliding
    friction, mostly) that a feed-forward torque ``-J_v^T F_t`` cancels while the force task is on;
    its magnitude is capped at ``friction_max`` N. 0 turns it off (as in revision 1 of these
    defaults, :data:`CONTROLLER_DEFAULTS`).
    """

    active: bool = True
    force_ref: float = 10.0
    kp: float = 0.3
    ki: float = 8.0
    leak: float = 0.5
    integral_limit: float = 10.0
    max_force: float = 40.0
    normal_damping: float = 30.0
    contact_threshold: float = 1.0
    friction_compensation: float = 1.0
    friction_max: float = 10.0

    def validate(self, source: str) -> None:
        _check_gains(source, "controller.force", self,
                     ("force_ref", "kp", "ki", "leak", "integral_limit", "max_force", "normal_damping",
                      "contact_threshold", "friction_compensation", "friction_max"))
        check_range(source, "controller.force.friction_compensation", self.friction_compensation, 0.0, 1.0)


@dataclass
class PostureConfig:
    """Posture (:class:`~scp_wbc.control.tasks.PostureTask`); ``q_ref`` null = robot home;
    ``nullspace`` projects it onto the null space of the tool Jacobian."""

    active: bool = True
    nullspace: bool = True
    weight: float = 1e-3
    kp: float = 25.0
    kd: float | None = None
    q_ref: list[float] | None = None

    def validate(self, source: str) -> None:
        _check_gains(source, "controller.posture", self, ("weight", "kp", "kd"))


@dataclass
class DampingConfig:
    """Joint-acceleration regularisation towards ``-kd dq`` (:class:`~scp_wbc.control.tasks.DampingTask`)."""

    active: bool = True
    weight: float = 1e-5
    kd: float = 5.0

    def validate(self, source: str) -> None:
        _check_gains(source, "controller.damping", self, ("weight", "kd"))


@dataclass
class SingularityConfig:
    """Damped least squares along the tool Jacobian's near-singular directions
    (:class:`~scp_wbc.control.tasks.SingularityDampingTask`).

    Where a singular value of the 6 x n tool Jacobian (m/rad and 1) is below ``threshold``, its
    right singular direction is regularised towards ``qdd = -kd dq`` (``kd`` 1/s; 0 bounds the
    acceleration only) with weight ``weight * (1 - (sigma / threshold)^2)``; above it the task adds
    nothing. On the three tasks the iiwa14 stays above 0.13 on the whiteboard and falls to 0.00 to
    0.05 on the windscreen when its shoulder (q2) and wrist (q6) both near zero.
    """

    active: bool = True
    threshold: float = 0.1
    weight: float = 0.01
    kd: float = 0.0

    def validate(self, source: str) -> None:
        check_range(source, "controller.singularity.threshold", self.threshold, 0.0, 10.0)
        _check_gains(source, "controller.singularity", self, ("weight", "kd"))


@dataclass
class LimitsConfig:
    """Hard joint limits in the QP.

    ``position_margin`` rad is kept from each position limit; the braking distance uses the
    deceleration ``brake_fraction * a_max``. ``velocity_margin`` / ``torque_margin`` are fractions
    of ``v_max`` / ``tau_max`` kept in reserve. With ``external_torque`` the position limit also
    brakes against the joint acceleration the QP does not command: the momentum observer's
    external joint torque plus the force task's feed-forward, through ``M^-1``
    (:meth:`~scp_wbc.control.limits.JointPositionLimit.set_disturbance`); an impact or a push
    towards a limit then cannot carry a joint past it. With ``velocity_external_torque`` the
    velocity limit counts the same acceleration (off by default: the windscreen trials ride the
    velocity limit, and every result was run without it). ``working_range``: the position limit
    is the robot file's ``limits.working_range`` where it narrows the URDF's (default); off, the
    URDF's position limits alone, as the controller was before the robot file had the key (the
    committed free-form and windscreen datasets were recorded so).
    """

    position: bool = True
    working_range: bool = True
    external_torque: bool = True
    velocity_external_torque: bool = False
    velocity: bool = True
    torque: bool = True
    position_margin: float = 0.05
    brake_fraction: float = 0.5
    velocity_margin: float = 0.05
    torque_margin: float = 0.02

    def validate(self, source: str) -> None:
        check_range(source, "controller.limits.position_margin", self.position_margin, 0.0, 0.5)
        check_range(source, "controller.limits.brake_fraction", self.brake_fraction, 1e-3, 1.0)
        check_range(source, "controller.limits.velocity_margin", self.velocity_margin, 0.0, 0.9)
        check_range(source, "controller.limits.torque_margin", self.torque_margin, 0.0, 0.9)


@dataclass
class ApproachLimitConfig:
    """How fast the tool may move into the surface
    (:class:`~scp_wbc.control.limits.SurfaceApproachLimit`; needs a contact frame).

    The allowed speed towards the surface is ``sqrt(touch_speed^2 + 2 approach_decel d) -
    touch_speed f / force_limit`` (m/s; ``d`` m the tool's height above the contact frame's
    tangent plane, ``f`` N the estimated normal force, ``approach_decel`` m/s^2 the braking
    deceleration): the tool touches at ``touch_speed`` and stops pressing at ``force_limit``.
    ``brake_time`` s is the time constant with which the normal velocity is brought back under it.
    The row predicts the normal acceleration from the QP's joint accelerations plus what the QP
    does not see: the force task's push and the estimated normal contact force, or with
    ``external_torque`` the momentum observer's whole external joint torque (friction and moments
    of the contact too). The QP is solved with the row only when its
    solution without it breaks the bound, so while the bound holds nothing changes. The force
    command's excess over the measured force can be made to fade out of that prediction as the
    tool presses, reaching zero at ``contact_force`` N (``None``, the default: never): in contact
    the surface takes it up, and counting it there cancels the force task's integral and holds
    the pressed force below its reference (about 2 N on the windscreen). The default keeps the
    controller the committed whiteboard demonstrations and the results were made with (the
    free-form and windscreen demonstrations were recorded before the limit existed: ``active``
    off).
    """

    active: bool = True
    touch_speed: float = 0.05
    approach_decel: float = 1.5
    force_limit: float = 30.0
    brake_time: float = 0.05
    external_torque: bool = False
    contact_force: float | None = None

    def validate(self, source: str) -> None:
        check_range(source, "controller.approach_limit.touch_speed", self.touch_speed, 1e-4, 10.0)
        check_range(source, "controller.approach_limit.approach_decel", self.approach_decel, 1e-3, 100.0)
        check_range(source, "controller.approach_limit.force_limit", self.force_limit, 1e-3)
        check_range(source, "controller.approach_limit.brake_time", self.brake_time, 1e-3, 10.0)
        if self.contact_force is not None:
            check_range(source, "controller.approach_limit.contact_force", self.contact_force, 1e-3)


@dataclass
class EstimatorConfig:
    """Generalised momentum observer (:class:`~scp_wbc.control.estimation.MomentumObserver`).

    ``gain`` 1/s (observer bandwidth); ``pinv_damping`` is the damping of the pseudo-inverse of
    J^T (N m); ``force_only`` estimates the 3-D tool force only (point contact) instead of a wrench;
    ``tare_on_contact`` zeroes the residual (joint space) when a contact frame becomes active, like
    taring a force sensor before touching, which removes the static part of the model error; after
    the first tare it re-tares only while the estimated tool force is below ``retare_max_force``
    N (the tool is in free space).
    """

    gain: float = 60.0
    pinv_damping: float = 1e-3
    force_only: bool = False
    model_joint_damping: bool = True
    tare_on_contact: bool = True
    retare_max_force: float = 2.0

    def validate(self, source: str) -> None:
        check_range(source, "controller.estimator.gain", self.gain, 1e-3, 1e4)
        check_range(source, "controller.estimator.retare_max_force", self.retare_max_force, 0.0)
        check_range(source, "controller.estimator.pinv_damping", self.pinv_damping, 0.0)


@dataclass
class ImpedanceConfig:
    """Cartesian impedance law (``mode: impedance``, the ACP baseline).

    ``stiffness`` [N/m x3, N m/rad x3] is the default when a reference carries none;
    damping ``D = 2 damping_ratio sqrt(K Lambda)`` with the task-space inertia's diagonal along the
    stiffness's axes.
    ``enforce_limits`` passes the impedance torque through the limit QP (joint position viability,
    velocity and torque limits; unchanged while none binds); otherwise it is only clipped to the
    torque limits. ``rotate_stiffness``: a stiffness given along a frame's axes (ACP's, along the
    tool's) acts as the full world matrix ``R K R^T``; off, only that matrix's diagonal acts (as in
    revisions 1 and 2 of these defaults, :data:`CONTROLLER_DEFAULTS`), which on a tilted tool mixes
    the stiff tangential axes into the normal one.
    """

    stiffness: list[float] = field(default_factory=lambda: [800.0, 800.0, 800.0, 60.0, 60.0, 60.0])
    damping_ratio: float = 1.0
    nullspace_stiffness: float = 10.0
    nullspace_damping: float | None = None
    enforce_limits: bool = True
    rotate_stiffness: bool = True

    def validate(self, source: str) -> None:
        if len(self.stiffness) != 6 or any(k < 0 for k in self.stiffness):
            raise ConfigError(f"{source}: key 'controller.impedance.stiffness': expected 6 values >= 0")
        check_range(source, "controller.impedance.damping_ratio", self.damping_ratio, 0.0)
        check_range(source, "controller.impedance.nullspace_stiffness", self.nullspace_stiffness, 0.0)


@dataclass
class ControllerConfig:
    """The ``controller:`` block of a task file.

    ``mode: qp`` runs the task-space QP; ``mode: impedance`` the Cartesian impedance law.
    ``backend`` picks the QP solver (``proxsuite`` keeps a warm-started dense QP object; the
    others go through qpsolvers). ``fallback_damping`` N m s/rad is the joint damping of the
    safe torque used when the QP fails. ``compensate_joint_damping`` adds the model's viscous
    joint damping ``D dq`` to the torque.
    """

    mode: Literal["qp", "impedance"] = "qp"
    backend: Backend = "proxsuite"
    frame: FrameTaskConfig = field(default_factory=FrameTaskConfig)
    normal_alignment: NormalAlignmentConfig = field(default_factory=NormalAlignmentConfig)
    force: ContactForceConfig = field(default_factory=ContactForceConfig)
    posture: PostureConfig = field(default_factory=PostureConfig)
    damping: DampingConfig = field(default_factory=DampingConfig)
    singularity: SingularityConfig = field(default_factory=SingularityConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    approach_limit: ApproachLimitConfig = field(default_factory=ApproachLimitConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    impedance: ImpedanceConfig = field(default_factory=ImpedanceConfig)
    regularisation: float = 1e-8
    fallback_damping: float = 5.0
    compensate_joint_damping: bool = True
    qp_eps: float = 1e-9
    qp_max_iter: int = 200

    def validate(self, source: str) -> None:
        check_range(source, "controller.regularisation", self.regularisation, 0.0)
        check_range(source, "controller.fallback_damping", self.fallback_damping, 0.0)
        check_range(source, "controller.qp_eps", self.qp_eps, 1e-14, 1e-2)
        check_range(source, "controller.qp_max_iter", self.qp_max_iter, 1)


#: Revision of :class:`ControllerConfig`'s defaults. What was recorded under an earlier revision
#: (an evaluation's ``spec.json``, a dataset's attributes) runs again with :func:`defaults_options`.
CONTROLLER_DEFAULTS = 3
_DEFAULTS_OPTIONS: dict[int, tuple[str, ...]] = {
    1: ("force.friction_compensation=0", "impedance.rotate_stiffness=false"),
    2: ("impedance.rotate_stiffness=false",),
    3: (),
}


#: Controller keys added since evaluations record the configuration they ran (``resolved.json``),
#: each with the value under which the controller runs as it did before the key existed. A record
#: without such a key ran with that value (:func:`scp_wbc.eval.loop_eval.read_resolved`).
ADDED_KEYS: dict[str, object] = {
    "impedance.rotate_stiffness": False,
    "limits.working_range": True,
}


def defaults_options(revision: int) -> list[str]:
    """The ``KEY=VALUE`` options of the ``controller:`` block that turn today's defaults into those
    of ``revision``: 1, before the friction feed-forward was on by default; 2, before the impedance
    law rotated a tool-frame stiffness as a whole (``impedance.rotate_stiffness``); 3, today's.

    Raises:
        ConfigError: an unknown revision.
    """
    if revision not in _DEFAULTS_OPTIONS:
        raise ConfigError(f"controller defaults revision {revision!r} is unknown; known: "
                          f"{', '.join(map(str, sorted(_DEFAULTS_OPTIONS)))}")
    return list(_DEFAULTS_OPTIONS[revision])
