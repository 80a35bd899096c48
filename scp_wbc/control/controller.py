"""WholeBodyController: task-space QP over joint accelerations, torques out, at 1 kHz."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.lapack import dposv

from scp_wbc.control.config import ControllerConfig
from scp_wbc.control.estimation import MomentumObserver
from scp_wbc.control.impedance import CartesianImpedance
from scp_wbc.control.limits import JointPositionLimit, JointTorqueLimit, JointVelocityLimit, SurfaceApproachLimit
from scp_wbc.control.qp import DenseQP, QPResult
from scp_wbc.control.reference import ContactFrame, Reference, surface_rotation
from scp_wbc.control.state import RobotState
from scp_wbc.control.tasks import (ContactForceTask, DampingTask, FrameTask, NormalAlignmentTask, PostureTask,
                                   SingularityDampingTask)
from scp_wbc.robot import RobotModel


@dataclass
class ControlStatus:
    """What happened in one tick.

    ``solve_time`` (s) and ``iterations`` of the QP; ``active_limits`` names the binding rows
    (``"position[3]"``..., ``"approach"`` when the surface approach limit bound the solution,
    ``"approach (infeasible)"`` when the QP with it had no solution and the one without it was
    kept); ``task_errors`` holds ``position`` (m), ``orientation`` (rad),
    ``alignment`` (rad) and ``force`` (N, reference - estimate) where defined; ``sigma_min`` is
    the smallest singular value of the tool Jacobian (nan while the singularity task is off);
    ``fallback`` is set (with ``fallback_reason``) when the safe torque replaced the QP's;
    ``clipped`` when the final torque had to be clipped to ``tau_max``; ``friction_force`` (N)
    the tangential force the friction feed-forward cancelled; ``stage_times`` (s) per stage.
    """

    solve_time: float = 0.0
    iterations: int = 0
    active_limits: list[str] = field(default_factory=list)
    task_errors: dict[str, float] = field(default_factory=dict)
    fallback: bool = False
    fallback_reason: str = ""
    clipped: bool = False
    force_command: float = 0.0
    force_estimate: float = 0.0
    friction_force: float = 0.0
    sigma_min: float = math.nan
    qdd: np.ndarray | None = None
    stage_times: dict[str, float] = field(default_factory=dict)


class WholeBodyController:
    """Joint torques from a tool reference and the surface contact frame.

    Each :meth:`update` runs pinocchio once (:class:`RobotState`), advances the momentum observer,
    stacks the active tasks (frame, normal alignment, posture, damping, singularity damping) into a
    least-squares cost over ``qdd`` and the limits (position viability, braking also against the
    observer's external torque; velocity; torque) into bounds, solves one dense QP (again with
    the surface approach limit's row when the first solution breaks it) and returns
    ``tau = M qdd + h + tau_bias``, ``tau_bias = -J^T n f_cmd`` (force task) ``- J^T F_t``
    (friction feed-forward, when on) ``+ D dq`` (damping compensation). If the QP fails or
    anything is non-finite it returns the safe torque ``g + D dq - k_fb dq`` and flags
    ``fallback``. The torque is always clipped to ``tau_max``.
    """

    def __init__(self, robot: RobotModel, config: ControllerConfig | None = None, dt: float = 1e-3,
                 backend: str | None = None) -> None:
        self.robot = robot
        self.n = robot.n
        self.dt = dt
        self.state = RobotState(robot)
        self.config = ControllerConfig() if config is None else config
        self._backend = backend
        self.frame_task = FrameTask()
        self.alignment_task = NormalAlignmentTask()
        self.force_task = ContactForceTask()
        self.posture_task = PostureTask(robot.q_home)
        self.damping_task = DampingTask()
        self.singularity_task = SingularityDampingTask()
        self.qp: DenseQP | None = None
        self._qp_approach: DenseQP | None = None
        self.configure(self.config)
        self._last_tau = robot.gravity(robot.q_home)
        self._was_active = False
        self._tared = False
        self.fail_next_solve = False  # test hook: the next QP solve is treated as failed

    # ----------------------------------------------------------------- configuration
    def configure(self, config: ControllerConfig) -> None:
        """Apply a (new) configuration: gains, weights, active tasks, limits, backend."""
        c = config
        self.config = c
        f = c.frame
        self.frame_task.frame = f.frame
        self.frame_task.set_gains(f.weight_tangential, f.weight_normal, f.weight_orientation, f.kp_position,
                                  f.kd_position, f.kp_orientation, f.kd_orientation, f.mask)
        self.frame_task.set_speed_limits(f.max_linear_speed, f.max_angular_speed)
        self.frame_task.normal_damping = c.force.normal_damping
        self.alignment_task.set_gains(c.normal_alignment.weight, c.normal_alignment.kp, c.normal_alignment.kd)
        fc = c.force
        self.force_task.set_gains(fc.force_ref, fc.kp, fc.ki, fc.leak, fc.integral_limit, fc.max_force,
                                  fc.contact_threshold)
        self.posture_task.set_gains(c.posture.weight, c.posture.kp, c.posture.kd)
        self.posture_task.nullspace = c.posture.nullspace and c.frame.active  # no tool task: plain posture
        if c.posture.q_ref is not None:
            if len(c.posture.q_ref) != self.n:
                raise ValueError(f"controller.posture.q_ref: expected {self.n} values, got {len(c.posture.q_ref)}")
            self.posture_task.q_ref = np.asarray(c.posture.q_ref, float)
        self.damping_task.weight, self.damping_task.kd = c.damping.weight, c.damping.kd
        sc, st = c.singularity, self.singularity_task
        st.threshold, st.weight, st.kd = sc.threshold, sc.weight, sc.kd
        r, lim = self.robot, c.limits
        q_lo, q_hi = (r.work_min, r.work_max) if lim.working_range else (r.q_min, r.q_max)
        self.position_limit = JointPositionLimit(q_lo, q_hi, r.a_max, lim.position_margin, lim.brake_fraction)
        self.velocity_limit = JointVelocityLimit(r.v_max, lim.velocity_margin)
        self.torque_limit = JointTorqueLimit(r.tau_max, lim.torque_margin)
        al = c.approach_limit
        self.approach_limit = SurfaceApproachLimit(al.touch_speed, al.approach_decel, al.force_limit, al.brake_time,
                                                   al.contact_force)
        self.estimator = MomentumObserver(r, c.estimator.gain, c.estimator.pinv_damping, c.estimator.force_only,
                                          c.estimator.model_joint_damping)
        ic = c.impedance
        self.impedance = CartesianImpedance(self.posture_task.q_ref, ic.damping_ratio, ic.nullspace_stiffness,
                                            ic.nullspace_damping)
        backend = self._backend or c.backend
        if self.qp is None or self.qp.backend != backend:
            self.qp = DenseQP(self.n, self.n, backend, c.qp_eps, c.qp_max_iter)
            self._qp_approach = DenseQP(self.n, self.n + 1, backend, c.qp_eps, c.qp_max_iter)
        for qp in (self.qp, self._qp_approach):
            qp.eps, qp.max_iter = c.qp_eps, c.qp_max_iter
        self._damp_comp = r.damping.copy() if c.compensate_joint_damping else np.zeros(self.n)
        self._reg = c.regularisation * np.eye(self.n)
        self._tau_active = self.torque_limit.tau_lim * (1.0 - 1e-6)
        # cheap pre-check: box bounds are O(v_max / dt); the exact test runs only when one is near
        self._box_tol = 1e-5 * float(2.0 * np.max(r.v_max) / self.dt + np.max(r.a_max))
        self._big = 1e6 * np.ones(self.n)

    @property
    def backend(self) -> str:
        return self.qp.backend

    def set_mode(self, mode: str) -> None:
        """Switch between ``"qp"`` and ``"impedance"``."""
        if mode not in ("qp", "impedance"):
            raise ValueError(f"controller mode must be 'qp' or 'impedance', got {mode!r}")
        self.config.mode = mode

    def reset(self, q: np.ndarray) -> None:
        """Start a new episode at ``q``: observer, force integrator and warm start are reset."""
        self.estimator.reset()
        self.force_task.reset()
        self.qp.reset()
        self._qp_approach.reset()
        self._was_active = False
        self._tared = False
        self.state.update(np.asarray(q, float), np.zeros(self.n))
        self._last_tau = self.state.g.copy()

    # ----------------------------------------------------------------- control
    def safe_torque(self, dq: np.ndarray) -> np.ndarray:
        """Gravity compensation plus joint damping (N m), unclipped, at the last state."""
        return self.state.g + self._damp_comp * dq - self.config.fallback_damping * dq

    def _finish(self, tau: np.ndarray, status: ControlStatus) -> tuple[np.ndarray, ControlStatus]:
        tau_max = self.robot.tau_max
        if not math.isfinite(float(tau.sum())):
            tau = np.zeros(self.n)
            status.fallback, status.fallback_reason = True, status.fallback_reason or "non-finite torque"
        if (np.abs(tau) - tau_max).max() > 0.0:
            tau = np.minimum(np.maximum(tau, -tau_max), tau_max)
            status.clipped = True
        self._last_tau = tau
        return tau, status

    def _fallback(self, status: ControlStatus, reason: str, dq: np.ndarray) -> tuple[np.ndarray, ControlStatus]:
        status.fallback, status.fallback_reason = True, reason
        return self._finish(self.safe_torque(dq), status)

    def update(self, q: np.ndarray, dq: np.ndarray, tau_measured: np.ndarray | None, reference: Reference,
               contact: ContactFrame | None = None) -> tuple[np.ndarray, ControlStatus]:
        """One control tick.

        Args:
            q, dq: measured joint positions (rad) and velocities (rad/s), arm order.
            tau_measured: joint torque applied over the last period (N m), for the observer; None skips it.
            reference: tool reference (world).
            contact: surface frame at the tool; ``active`` turns on force control and alignment.

        Returns:
            (tau (n,) N m, within ``+-tau_max``; :class:`ControlStatus`).
        """
        perf = time.perf_counter
        t0 = perf()
        status = ControlStatus()
        times = status.stage_times
        q = np.asarray(q, float)
        dq = np.asarray(dq, float)
        if not math.isfinite(float(q.sum() + dq.sum())):
            status.fallback, status.fallback_reason = True, "non-finite state"
            return self._finish(self.state.g.copy(), status)
        state = self.state
        state.update(q, dq)
        t1 = perf()
        times["model"] = t1 - t0
        if tau_measured is not None and math.isfinite(float(np.sum(tau_measured))):
            self.estimator.update(state, np.asarray(tau_measured, float), self.dt)
        t2 = perf()
        times["estimator"] = t2 - t1
        if not reference.is_finite() or (contact is not None and not contact.is_finite()):
            self.force_task.reset()
            return self._fallback(status, "non-finite reference", dq)
        if self.config.mode == "impedance":
            return self._impedance_tick(state, reference, status, t2)
        return self._qp_tick(state, reference, contact, status, t2)

    def _qp_tick(self, state: RobotState, reference: Reference, contact: ContactFrame | None,
                 status: ControlStatus, t2: float) -> tuple[np.ndarray, ControlStatus]:
        perf = time.perf_counter
        c = self.config
        times = status.stage_times
        dq = state.dq
        ft = self.frame_task
        ft.set_target(reference.pose, reference.twist, reference.accel)
        in_contact = contact is not None and contact.active
        if in_contact and not self._was_active and c.estimator.tare_on_contact:
            # a contact frame that comes back on while the tool still presses keeps the old tare
            # (taring then would explain a real contact force away as model error)
            if not self._tared or np.linalg.norm(self.estimator.wrench[:3]) < c.estimator.retare_max_force:
                self.estimator.tare(state)
                self._tared = True
        self._was_active = in_contact
        bias = self._damp_comp * dq
        feed_forward = None
        rows_A, rows_b = [], []
        R_s = None
        if contact is not None:
            R_s = surface_rotation(contact.normal, reference.pose[:3, 0])
        ft.set_surface_rotation(R_s)
        force_on = in_contact and c.force.active
        ft.normal_free = force_on
        f_cmd = 0.0
        if force_on:
            ftask = self.force_task
            ftask.set_contact(contact.point, R_s[:, 2])
            f_est = self.estimator.normal_force(R_s[:, 2])
            f_ref = reference.force_normal if reference.force_normal is not None else c.force.force_ref
            f_cmd = ftask.update(f_est, self.dt, f_ref)
            feed_forward = ftask.joint_torque(state)
            if c.force.friction_compensation > 0.0:
                tau_friction = self._friction_feed_forward(state, R_s[:, 2], status)
                feed_forward = feed_forward + tau_friction
            bias = bias + feed_forward
            status.force_command, status.force_estimate = f_cmd, f_est
            status.task_errors["force"] = ftask.force_error()
        else:
            self.force_task.reset()
        if c.frame.active:
            A, b = ft.compute_qp_objective(state)
            rows_A.append(A)
            rows_b.append(b)
            e = ft.last_error
            status.task_errors["position"] = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            status.task_errors["orientation"] = math.sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
        if in_contact and c.normal_alignment.active:
            at = self.alignment_task
            at.set_surface_rotation(R_s)
            if c.normal_alignment.follow_reference:
                at.set_reference_rates(ft.twist_ref[3:], ft.accel_ref[3:])
            else:
                at.set_reference_rates()
            A, b = at.compute_qp_objective(state)
            rows_A.append(A)
            rows_b.append(b)
            cos = -float(state.R[:, 2] @ R_s[:, 2])
            status.task_errors["alignment"] = math.acos(min(1.0, max(-1.0, cos)))
        if rows_A:
            A = np.concatenate(rows_A)
            H = A.T @ A
            H += self._reg
            g = -(A.T @ np.concatenate(rows_b))
        else:
            H, g = self._reg.copy(), np.zeros(self.n)
        # posture and damping enter through their normal equations (no n x n rows to stack)
        if c.posture.active:
            AtA, Atb = self.posture_task.compute_normal_equations(state)
            H += AtA
            g -= Atb
        if c.damping.active:
            AtA, Atb = self.damping_task.compute_normal_equations(state)
            H += AtA
            g -= Atb
        if c.singularity.active and c.frame.active:
            damped = self.singularity_task.compute_normal_equations(state)
            status.sigma_min = self.singularity_task.sigma_min
            if damped is not None:
                H += damped[0]
                g -= damped[1]
        t3 = perf()
        times["tasks"] = t3 - t2
        lb, ub, C, l, u, pb = self._limit_bounds(state, bias, feed_forward)
        t4 = perf()
        times["limits"] = t4 - t3
        if self.fail_next_solve:
            self.fail_next_solve = False
            times["qp"] = 0.0
            return self._fallback(status, "qp failed (injected)", dq)
        res = self.qp.solve(H, g, C, l, u, lb, ub)
        approach = ""
        if res.success and contact is not None and c.approach_limit.active:
            res, approach = self._approach_solve(res, state, contact, R_s[:, 2], f_cmd, (H, g, C, l, u, lb, ub))
        t5 = perf()
        times["qp"] = t5 - t4
        status.solve_time, status.iterations = res.solve_time, res.iterations
        if not res.success:
            return self._fallback(status, f"qp failed ({res.status})", dq)
        qdd = res.x
        status.qdd = qdd
        tau = state.M @ qdd + state.h + bias
        self._record_active(status, qdd, lb, ub, tau, pb)
        if approach:
            status.active_limits.append(approach)
        out = self._finish(tau, status)
        times["output"] = perf() - t5
        return out

    def _friction_feed_forward(self, state: RobotState, normal: np.ndarray, status: ControlStatus) -> np.ndarray:
        """Torque (n,) N m cancelling ``force.friction_compensation`` of the observer's tangential
        force at the tool (world, N; capped at ``force.friction_max``); its magnitude goes to
        ``status.friction_force``."""
        fc = self.config.force
        F = self.estimator.force
        F_t = F - float(F @ normal) * normal
        mag = math.sqrt(float(F_t @ F_t))
        scale = fc.friction_compensation
        if mag > fc.friction_max:
            scale *= fc.friction_max / mag
        status.friction_force = scale * mag
        return -scale * (state.J[:3].T @ F_t)

    def _approach_solve(self, res: QPResult, state: RobotState, contact: ContactFrame, normal: np.ndarray,
                        f_cmd: float, problem: tuple) -> tuple[QPResult, str]:
        """Check the first solution against the surface approach limit; when it breaks it, solve
        again with the limit's row. Returns (result, name for ``active_limits`` or "")."""
        al = self.approach_limit
        al.set_contact(contact.point, normal, self.estimator.normal_force(normal), f_cmd,
                       self.estimator.external_torque if self.config.approach_limit.external_torque else None)
        row = al.compute_bounds(state, self.dt)
        lower = float(row.lower[0])
        if float(row.C[0] @ res.x) >= lower - 1e-9 * max(1.0, abs(lower)):
            return res, ""
        H, g, C, l, u, lb, ub = problem
        res2 = self._qp_approach.solve(H, g, np.vstack([C, row.C]), np.concatenate([l, row.lower]),
                                       np.concatenate([u, row.upper]), lb, ub)
        if not res2.success:  # the joint limits come first: keep the solution that respects them
            res.solve_time += res2.solve_time
            return res, "approach (infeasible)"
        res2.solve_time += res.solve_time
        res2.iterations += res.iterations
        return res2, "approach"

    def _limit_bounds(self, state: RobotState, bias: np.ndarray, feed_forward: np.ndarray | None = None):
        """Box bounds (position viability and velocity) and torque rows for this tick.
        ``feed_forward`` (n,) N m: the force task's joint torque, part of ``bias``."""
        c = self.config
        dt = self.dt
        lb, ub = -self._big, self._big
        pb = None
        self.set_limit_disturbances(state, feed_forward)
        if c.limits.position:
            pb = self.position_limit.compute_bounds(state, dt)
            lb, ub = pb.lower, pb.upper
        if c.limits.velocity:
            vb = self.velocity_limit.compute_bounds(state, dt)
            lb, ub = np.maximum(lb, vb.lower), np.minimum(ub, vb.upper)
            if (lb > ub).any():  # position and velocity bounds disagree: the velocity bound wins
                bad = lb > ub
                pick = np.clip(0.5 * (lb + ub), vb.lower, vb.upper)
                lb, ub = np.where(bad, pick, lb), np.where(bad, pick, ub)
        if c.limits.torque:
            tb = self.torque_limit.compute_bounds(state, dt, bias)
            C, l, u = tb.C, tb.lower, tb.upper
        else:
            C, l, u = state.M, -self._big, self._big
        return lb, ub, C, l, u, pb

    def set_limit_disturbances(self, state: RobotState, feed_forward: np.ndarray | None = None) -> None:
        """Give the position limit (``limits.external_torque``) and the velocity limit
        (``limits.velocity_external_torque``) this tick's :meth:`disturbance_accel`, or none."""
        lc = self.config.limits
        counted = lc.external_torque or lc.velocity_external_torque
        accel = self.disturbance_accel(state, feed_forward) if counted else None
        self.position_limit.set_disturbance(accel if lc.external_torque else None)
        self.velocity_limit.set_disturbance(accel if lc.velocity_external_torque else None)

    def disturbance_accel(self, state: RobotState, feed_forward: np.ndarray | None = None) -> np.ndarray:
        """The joint acceleration (n,) rad/s^2 that the torque adds beyond the QP's ``qdd``: ``M^-1``
        (the observer's external joint torque + the force task's ``feed_forward``, N m), each joint's
        clipped to what half its torque limit gives (``tau_lim / (2 M_jj)``), so that braking
        against it stays within the torque limit."""
        tau = self.estimator.external_torque if feed_forward is None else self.estimator.external_torque + feed_forward
        a = dposv(state.M, tau)[1]
        cap = 0.5 * self.torque_limit.tau_lim / state.M.diagonal()
        return np.minimum(np.maximum(a, -cap), cap)

    def _record_active(self, status: ControlStatus, qdd: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                       tau: np.ndarray, pb) -> None:
        """Name the limits that bind at the solution (relative tolerance 1e-6)."""
        names = status.active_limits
        d = np.minimum(ub - qdd, qdd - lb)
        if d.min() <= self._box_tol:
            box = (qdd >= ub - 1e-6 * np.maximum(1.0, np.abs(ub))) | (qdd <= lb + 1e-6 * np.maximum(1.0, np.abs(lb)))
            for i in np.flatnonzero(box):
                hit_pos = pb is not None and (abs(qdd[i] - pb.upper[i]) <= 1e-6 * max(1.0, abs(pb.upper[i]))
                                              or abs(qdd[i] - pb.lower[i]) <= 1e-6 * max(1.0, abs(pb.lower[i])))
                names.append(f"{'position' if hit_pos else 'velocity'}[{i}]")
        if self.config.limits.torque:
            over = np.abs(tau) - self._tau_active
            if over.max() >= 0.0:
                names.extend(f"torque[{i}]" for i in np.flatnonzero(over >= 0.0))

    def _impedance_tick(self, state: RobotState, reference: Reference, status: ControlStatus,
                        t2: float) -> tuple[np.ndarray, ControlStatus]:
        """Cartesian impedance torque; with ``impedance.enforce_limits`` it is filtered through the
        QP ``min (qdd - qdd_imp)^T M (qdd - qdd_imp)`` under all limits, which returns it unchanged
        while no limit binds."""
        perf = time.perf_counter
        times = status.stage_times
        stiffness = np.asarray(reference.stiffness if reference.stiffness is not None
                               else self.config.impedance.stiffness, float)
        if (stiffness < 0).any():
            return self._fallback(status, "negative stiffness", state.dq)
        frame = reference.stiffness_frame
        if frame is not None and not self.config.impedance.rotate_stiffness:  # revisions 1, 2: the diagonal
            R2 = np.asarray(frame, float) ** 2
            stiffness = np.concatenate([R2 @ stiffness[:3], R2 @ stiffness[3:]])
            frame = None
        bias = self._damp_comp * state.dq
        tau = self.impedance.compute(state, reference.pose, stiffness, reference.twist, frame) + bias
        lim = self.torque_limit.tau_lim
        if (np.abs(tau) > lim).any():  # what cannot be applied is not asked of the QP either
            status.active_limits.extend(f"torque[{i}]" for i in np.flatnonzero(np.abs(tau) > lim))
            tau = np.clip(tau, -lim, lim)
        status.task_errors["position"] = float(np.linalg.norm(reference.pose[:3, 3] - state.p))
        t3 = perf()
        times["tasks"] = t3 - t2
        if not self.config.impedance.enforce_limits:
            return self._finish(tau, status)
        lb, ub, C, l, u, pb = self._limit_bounds(state, bias)
        t4 = perf()
        times["limits"] = t4 - t3
        H = state.M + self._reg
        g = state.h + bias - tau
        if self.fail_next_solve:
            self.fail_next_solve = False
            return self._fallback(status, "qp failed (injected)", state.dq)
        res = self.qp.solve(H, g, C, l, u, lb, ub)
        times["qp"] = perf() - t4
        status.solve_time, status.iterations = res.solve_time, res.iterations
        if not res.success:
            return self._fallback(status, f"qp failed ({res.status})", state.dq)
        status.qdd = res.x
        tau = state.M @ res.x + state.h + bias
        self._record_active(status, res.x, lb, ub, tau, pb)
        return self._finish(tau, status)
