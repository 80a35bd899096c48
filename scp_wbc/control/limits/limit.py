"""Limit base class: linear inequalities on the joint accelerations, ``G qdd <= h``."""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from scp_wbc.control.state import RobotState


@dataclass
class Bounds:
    """Two-sided rows ``lower <= C qdd <= upper``; ``C is None`` means box bounds on qdd itself."""

    C: np.ndarray | None
    lower: np.ndarray
    upper: np.ndarray


class Limit(abc.ABC):
    """A hard limit the QP must respect."""

    name: str = "limit"

    @abc.abstractmethod
    def compute_bounds(self, state: RobotState, dt: float, bias: np.ndarray | None = None) -> Bounds:
        """Two-sided rows at the current state for a control period ``dt`` (s). ``bias`` (n,) is
        the joint torque added to ``M qdd`` besides the QP (used by torque limits)."""

    def compute_qp_inequalities(self, state: RobotState, dt: float,
                                bias: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The same limit as ``G qdd <= h`` (rows [C; -C], [upper; -lower])."""
        b = self.compute_bounds(state, dt, bias)
        C = np.eye(state.n) if b.C is None else b.C
        return np.vstack([C, -C]), np.concatenate([b.upper, -b.lower])

    @staticmethod
    def active_rows(bounds: Bounds, qdd: np.ndarray, tol: float = 1e-6) -> np.ndarray:
        """Indices of rows at (or beyond) a bound for the solution ``qdd``."""
        v = qdd if bounds.C is None else bounds.C @ qdd
        scale = tol * np.maximum(1.0, np.abs(bounds.upper))
        lo_scale = tol * np.maximum(1.0, np.abs(bounds.lower))
        return np.flatnonzero((v >= bounds.upper - scale) | (v <= bounds.lower + lo_scale))


class DisturbedLimit(Limit):
    """A box limit on qdd that can brace against a joint acceleration the QP's ``qdd`` does not
    contain (rad/s^2: an external torque, a force feed-forward, through ``M^-1``)."""

    disturbance: np.ndarray | None = None

    def set_disturbance(self, accel: np.ndarray | None) -> None:
        """Joint acceleration (n,) rad/s^2 added to the QP's ``qdd`` this tick; None: none."""
        self.disturbance = None if accel is None else np.asarray(accel, float)

    def _brace(self, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Box bounds that hold for ``qdd + disturbance``: the part of the disturbance towards a
        bound moves that bound by as much; the part away from it is not relied on."""
        if self.disturbance is None:
            return lower, upper
        return lower - np.minimum(self.disturbance, 0.0), upper - np.maximum(self.disturbance, 0.0)
