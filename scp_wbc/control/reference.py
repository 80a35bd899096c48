"""What the controller is asked to do each tick: the tool reference and the contact frame."""

from __future__ import annotations

import math

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin


@dataclass
class Reference:
    """Tool reference in the world frame.

    Attributes:
        pose: (4, 4) world <- tool target.
        twist: (6,) reference tool velocity [v (m/s); w (rad/s)], world axes.
        accel: (6,) reference classical acceleration [m/s^2; rad/s^2], world axes (feed-forward).
        force_normal: normal force reference (N, pushing into the surface); ``None`` uses the
            configured ``force_ref``.
        stiffness: (6,) impedance stiffness [N/m x3; N m/rad x3] for ``mode: impedance``, along
            the axes of ``stiffness_frame``; ``None`` uses the configured default.
        stiffness_frame: (3, 3) world <- stiffness frame (e.g. the tool's rotation); ``None``:
            world axes.
    """

    pose: np.ndarray
    twist: np.ndarray = field(default_factory=lambda: np.zeros(6))
    accel: np.ndarray = field(default_factory=lambda: np.zeros(6))
    force_normal: float | None = None
    stiffness: np.ndarray | None = None
    stiffness_frame: np.ndarray | None = None

    def is_finite(self) -> bool:
        """True when every number in the reference is finite."""
        # a sum is non-finite iff some entry is (or it overflows, which is just as unusable)
        ok = math.isfinite(float(self.pose.sum() + self.twist.sum() + self.accel.sum()))
        if self.force_normal is not None:
            ok = ok and bool(np.isfinite(self.force_normal))
        if self.stiffness is not None:
            ok = ok and bool(np.all(np.isfinite(self.stiffness)))
        if self.stiffness_frame is not None:
            ok = ok and bool(np.all(np.isfinite(self.stiffness_frame)))
        return ok


@dataclass
class ContactFrame:
    """The surface at the tool.

    Attributes:
        point: (3,) contact point, world (m).
        normal: (3,) unit surface normal, world, pointing to the free side (towards the robot).
        active: True when the tool should be in contact (force control and alignment on).
    """

    point: np.ndarray
    normal: np.ndarray
    active: bool = True

    def is_finite(self) -> bool:
        return math.isfinite(float(self.point.sum() + self.normal.sum())) and float(self.normal @ self.normal) > 1e-18


def surface_rotation(normal: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """(3, 3) world rotation with columns (t1, t2, n): n = unit ``normal``, t1 = ``x_hint``
    projected onto the tangent plane (any tangent if ``x_hint`` is parallel to n), t2 = n x t1."""
    n = np.asarray(normal, float)
    n = n * (1.0 / math.sqrt(float(n @ n)))
    t1 = x_hint - n * float(n @ x_hint)
    norm2 = float(t1 @ t1)
    if norm2 < 1e-12:
        t1 = pin.skew(n) @ np.array([1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        norm2 = float(t1 @ t1)
    t1 = t1 * (1.0 / math.sqrt(norm2))
    R = np.empty((3, 3))
    R[:, 0] = t1
    R[:, 1] = pin.skew(n) @ t1
    R[:, 2] = n
    return R
