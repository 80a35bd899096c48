"""A bound on how fast the tool may move into the surface, from its distance and the contact force."""

from __future__ import annotations

import math

import numpy as np

from scp_wbc.control.limits.limit import Bounds, Limit
from scp_wbc.control.state import RobotState

#: the row's upper bound (m/s^2): none, but finite for the solvers
UNBOUNDED = 1e10


class SurfaceApproachLimit(Limit):
    """The tool's speed towards the surface, bounded by its height above it and the normal force.

    With the surface's point ``p_c`` and unit normal ``n`` (world, free side) at the tool, the
    tool point ``p`` has the height ``d = n . (p - p_c)`` (m) and the normal velocity
    ``v_n = n . v`` (m/s, < 0 towards the surface). The allowed approach speed (m/s) is::

        s(d, f) = sqrt(touch_speed^2 + 2 approach_decel max(d, 0)) - touch_speed f / force_limit

    with ``f`` the estimated normal force (N, >= 0): from high above the surface the tool may come
    down fast, braking at ``approach_decel`` (m/s^2) at most so that it touches at ``touch_speed``,
    and while it presses the allowed speed falls to zero at ``force_limit`` (above it, the tool
    must back off). The limit is a velocity damper (time constant ``brake_time`` s) on the margin
    ``v_n + s(d, f)``, which is kept from going negative: one row ``C qdd >= lower`` on the normal
    acceleration the robot will have::

        n . (J_v qdd + Jdot_v dq) + n^T J_v M^-1 (tau_ext - J_v^T n f_cmd) >= -(s + v_n) / brake_time - (ds/dd) v_n

    ``ds/dd`` is ``approach_decel / sqrt(...)`` above the plane and 0 below it: the bound tightens
    as the tool comes down and the row brakes for that too, so a tool that starts within the bound
    rides it down at ``approach_decel`` and touches at ``touch_speed``. The last term on the left
    is the normal acceleration from the joint torques the QP does not see, ``n^T J_v M^-1
    (tau_ext - J_v^T n f_cmd)``: the force task's command ``f_cmd`` (its torque is added beside the
    QP) pushes the tool in, and the external torque ``tau_ext`` (the momentum observer's estimate:
    the contact's normal force, its friction and moments) acts as it will. Without it a tool that
    starts pressing before it touches is accelerated into the surface by the whole command. With
    no external torque given, ``tau_ext = J_v^T n f`` (``lam (f - f_cmd)``, ``lam = n^T J_v M^-1
    J_v^T n`` 1/kg). The height is measured from the tangent plane at
    ``p_c``: on a curved surface it is approximate when the tool is far from ``p_c``.

    With ``contact_force`` set, once the tool presses on the surface, a net inward push of the
    unseen term (the force command above the measured force) fades out: it is weighted by ``w =
    max(0, 1 - f / contact_force)`` (1 in free space, 0 from ``contact_force`` N on); a net outward
    one (the surface pushing back harder than commanded) is always counted. In contact the command's
    excess is taken up by the surface, not turned into an acceleration into it: it is how the force
    task's integral overcomes what the normal force does not describe (the friction and moments of a
    tilted blade). Counted there, the row binds for good, cancels that integral, and the pressed
    force settles below the force reference. The velocity damper and the force limit hold in contact
    as elsewhere: a tool that moves in faster than ``s`` is still braked, and above ``force_limit``
    it is still pushed back.

    Call :meth:`set_contact` each tick before :meth:`compute_bounds`.
    """

    name = "approach"

    def __init__(self, touch_speed: float = 0.05, approach_decel: float = 1.5, force_limit: float = 30.0,
                 brake_time: float = 0.05, contact_force: float | None = None) -> None:
        self.touch_speed, self.approach_decel = touch_speed, approach_decel
        self.force_limit, self.brake_time = force_limit, brake_time
        self.contact_force = contact_force
        self.point = np.zeros(3)
        self.normal = np.array([0.0, 0.0, 1.0])
        self.force = 0.0
        self.force_command = 0.0
        self.external_torque: np.ndarray | None = None

    def set_contact(self, point: np.ndarray, normal: np.ndarray, force: float, force_command: float = 0.0,
                    external_torque: np.ndarray | None = None) -> None:
        """Surface point (3,) and unit normal (3,) at the tool (world, m); estimated normal force
        and the force task's command (N, pushing into the surface; 0 while force control is off);
        the estimated external joint torque (n,) N m, or None to count the normal force only."""
        self.point, self.normal = point, normal
        self.force, self.force_command = max(float(force), 0.0), float(force_command)
        self.external_torque = external_torque

    def allowed_speed(self, height: float, force: float) -> float:
        """``s(d, f)`` (m/s) for a height ``d`` (m) above the surface and a normal force (N)."""
        v = self.touch_speed
        return math.sqrt(v * v + 2.0 * self.approach_decel * max(height, 0.0)) - v * max(force, 0.0) / self.force_limit

    def unseen_weight(self, force: float) -> float:
        """Share (0..1) of a net inward unseen push counted at an estimated normal force (N): 1 in
        free space, falling linearly to 0 at ``contact_force``; always 1 when ``contact_force`` is None."""
        if self.contact_force is None:
            return 1.0
        return max(0.0, 1.0 - max(float(force), 0.0) / self.contact_force)

    def height(self, state: RobotState) -> float:
        """Tool height ``d`` (m) above the surface's tangent plane at the contact point."""
        return float(self.normal @ (state.p - self.point))

    def compute_bounds(self, state: RobotState, dt: float, bias: np.ndarray | None = None) -> Bounds:
        """One row ``n^T J_v qdd >= lower`` (upper unbounded); ``dt`` and ``bias`` are not used."""
        n = self.normal
        Jn = n @ state.J[:3]  # (n,)
        v_n = float(Jn @ state.dq)
        x = np.linalg.solve(state.M, Jn)  # M^-1 J_v^T n (M is symmetric)
        lam = float(Jn @ x)
        if self.external_torque is None:
            unseen = lam * (self.force - self.force_command)
        else:
            unseen = float(x @ self.external_torque) - lam * self.force_command
        if unseen < 0.0:  # pushing in: taken up by the surface once the tool presses on it
            unseen *= self.unseen_weight(self.force)
        d = self.height(state)
        s = self.allowed_speed(d, self.force)
        v = self.touch_speed
        ds = self.approach_decel * v_n / math.sqrt(v * v + 2.0 * self.approach_decel * d) if d > 0.0 else 0.0
        lower = -(s + v_n) / self.brake_time - ds - float(n @ state.dJdq[:3]) - unseen
        return Bounds(Jn[None, :], np.array([lower]), np.array([UNBOUNDED]))
