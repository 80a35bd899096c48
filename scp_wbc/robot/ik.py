"""Pose inverse kinematics with placo's ``KinematicsSolver`` (start configurations, reachability).

placo reads the robot's resolved URDF itself (``RobotModel.urdf_path``). Its floating base is
placed at ``robot.base_pose`` and masked, so every target is a world pose like the rest of the
project. The tool frame is not in the URDF: a tool target ``T`` becomes the flange target
``T @ inv(tool_offset)``. Joint limits are those of the ``RobotModel`` (YAML overrides included)
and are hard constraints of placo's QP; a failed solve restarts from random configurations.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from scp_wbc.robot.model import RobotModel


class IKError(ValueError):
    """An IK request is malformed (non-finite or non-rigid target, wrong q0 shape, unknown frame)."""


@dataclass
class IKResult:
    """Outcome of one pose IK solve.

    ``q`` (n,) rad, best configuration found (inside the joint limits); ``pos_err`` (m) and
    ``ori_err_deg`` (deg) are the remaining errors of the requested frame at ``q``;
    ``iterations`` counts QP steps over all restarts; ``success`` means both errors are within
    the tolerances.
    """

    q: np.ndarray
    pos_err: float
    ori_err_deg: float
    iterations: int
    success: bool


def check_pose(target: Any, what: str = "target") -> np.ndarray:
    """Return ``target`` as a float (4, 4) rigid transform or raise :class:`IKError`."""
    T = np.asarray(target, dtype=float)
    if T.shape != (4, 4):
        raise IKError(f"IK {what} must be a 4x4 homogeneous transform, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise IKError(f"IK {what} contains NaN or inf: {T.tolist()}")
    R = T[:3, :3]
    if (np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or abs(np.linalg.det(R) - 1.0) > 1e-6
            or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9):
        raise IKError(f"IK {what} is not a rigid transform (rotation must be orthonormal with det +1, "
                      "last row [0 0 0 1])")
    return T


def pose_error(T: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """(position error m, orientation error deg) between two 4x4 poses."""
    dp = float(np.linalg.norm(T[:3, 3] - target[:3, 3]))
    c = (np.trace(target[:3, :3].T @ T[:3, :3]) - 1.0) / 2.0
    return dp, float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


class PoseIK:
    """Reusable pose IK for one robot and one frame (keeps the placo robot and solver alive).

    Args:
        robot: the arm; its current tool offset is read at every solve.
        frame: frame to place; ``None`` or ``robot.tool_frame`` -> the tool, otherwise a URDF frame.
        pos_tol: success tolerance on position (m).
        ori_tol_deg: success tolerance on orientation (deg).
        max_iterations: QP steps per attempt.
        restarts: extra attempts from random configurations when an attempt fails.
        orientation_weight: weight of the orientation error (rad) against position (m).
    """

    def __init__(self, robot: RobotModel, frame: str | None = None, *, pos_tol: float = 1e-5,
                 ori_tol_deg: float = 0.01, max_iterations: int = 200, restarts: int = 20,
                 orientation_weight: float = 1.0):
        import placo

        if pos_tol <= 0 or ori_tol_deg <= 0 or max_iterations < 1 or restarts < 0:
            raise IKError("IK tolerances must be > 0, max_iterations >= 1, restarts >= 0")
        self.robot = robot
        self.pos_tol = float(pos_tol)
        self.ori_tol_deg = float(ori_tol_deg)
        self.max_iterations = int(max_iterations)
        self.restarts = int(restarts)
        self._tool = frame is None or frame == robot.tool_frame
        self.frame = robot.flange_frame if self._tool else frame
        self._wrapper = placo.RobotWrapper(str(robot.urdf_path), placo.Flags.ignore_collisions)
        names = list(self._wrapper.frame_names())
        if self.frame not in names:
            raise IKError(f"IK frame '{self.frame}' is not a frame of {robot.urdf_path.name}")
        for j, name in enumerate(robot.joint_names):
            self._wrapper.set_joint_limits(name, float(robot.work_min[j]), float(robot.work_max[j]))
        self._wrapper.set_T_world_fbase(np.asarray(robot.base_pose, float))
        self._solver = placo.KinematicsSolver(self._wrapper)
        self._solver.mask_fbase(True)
        self._solver.enable_joint_limits(True)
        self._solver.enable_velocity_limits(False)
        self._task = self._solver.add_frame_task(self.frame, np.eye(4))
        self._task.configure("ik_target", "soft", 1.0, float(orientation_weight))

    def _frame_target(self, target: np.ndarray) -> np.ndarray:
        return target @ np.linalg.inv(self.robot.tool_offset) if self._tool else target

    def _set_q(self, q: np.ndarray) -> None:
        for j, name in enumerate(self.robot.joint_names):
            self._wrapper.set_joint(name, float(q[j]))
        self._wrapper.update_kinematics()

    def _get_q(self) -> np.ndarray:
        return np.array([self._wrapper.get_joint(name) for name in self.robot.joint_names])

    def _errors(self, frame_target: np.ndarray) -> tuple[float, float]:
        return pose_error(self._wrapper.get_T_world_frame(self.frame), frame_target)

    def _attempt(self, q_start: np.ndarray, frame_target: np.ndarray) -> tuple[np.ndarray, float, float, int]:
        self._set_q(q_start)
        best = (q_start.copy(), *self._errors(frame_target))
        cost_best = best[1] + np.radians(best[2])
        stall = 0
        it = 0
        for it in range(1, self.max_iterations + 1):
            self._solver.solve(True)
            self._wrapper.update_kinematics()
            dp, da = self._errors(frame_target)
            cost = dp + np.radians(da)
            if cost < cost_best - 1e-9:
                stall = 0 if cost < 0.99 * cost_best else stall + 1
                best, cost_best = (self._get_q(), dp, da), cost
            else:
                stall += 1
            if dp <= self.pos_tol and da <= self.ori_tol_deg:
                break
            if stall >= 15:  # stuck against a joint limit or in a local minimum
                break
        return best[0], best[1], best[2], it

    def solve(self, target: np.ndarray, q0: np.ndarray | None = None, seed: int = 0) -> IKResult:
        """Configuration placing the frame at ``target`` (4x4, world), starting from ``q0``
        (default ``robot.q_home``); restarts draw from ``np.random.default_rng(seed)``."""
        target = check_pose(target)
        robot = self.robot
        if q0 is None:
            q0 = robot.q_home
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != (robot.n,) or not np.all(np.isfinite(q0)):
            raise IKError(f"IK q0 must be {robot.n} finite joint values, got {q0.tolist()}")
        q0 = np.clip(q0, robot.work_min, robot.work_max)  # a start outside the limits would make the QP infeasible
        frame_target = self._frame_target(target)
        rng = np.random.default_rng(seed)
        self._task.T_world_frame = frame_target
        best: tuple[np.ndarray, float, float] | None = None
        total = 0
        q_start = q0
        for attempt in range(self.restarts + 1):
            q, dp, da, it = self._attempt(q_start, frame_target)
            total += it
            if best is None or dp + np.radians(da) < best[1] + np.radians(best[2]):
                best = (q, dp, da)
            if dp <= self.pos_tol and da <= self.ori_tol_deg:
                break
            q_start = robot.random_configuration(rng, margin=0.05, working=True)
        q, dp, da = best
        ok = dp <= self.pos_tol and da <= self.ori_tol_deg and robot.within_limits(q, 1e-6, working=True)
        return IKResult(q=q, pos_err=dp, ori_err_deg=da, iterations=total, success=bool(ok))


def solve_pose_ik(robot: RobotModel, target: np.ndarray, q0: np.ndarray | None = None,
                  frame: str | None = None, *, pos_tol: float = 1e-5, ori_tol_deg: float = 0.01,
                  max_iterations: int = 200, restarts: int = 20, seed: int = 0) -> IKResult:
    """Joint configuration that puts ``frame`` (default: the tool) at ``target`` (4x4, world).

    Joint limits are respected; an unreachable target returns ``success=False`` with the closest
    configuration found. Raises :class:`IKError` for a malformed target or ``q0``.
    """
    ik = PoseIK(robot, frame, pos_tol=pos_tol, ori_tol_deg=ori_tol_deg,
                max_iterations=max_iterations, restarts=restarts)
    return ik.solve(target, q0=q0, seed=seed)


class MinkPoseIK:
    """The same pose IK with mink on the MuJoCo model of the robot's URDF (independent engine, used
    to cross-check placo and as a benchmark peer). The tool is a MuJoCo site at the tool frame.

    Joint limits: ``mink.ConfigurationLimit``; steps ``solve_ik`` (daqp) at ``dt`` until the
    errors are below the tolerances or ``max_iterations``.
    """

    def __init__(self, robot: RobotModel, *, pos_tol: float = 1e-5, ori_tol_deg: float = 0.01,
                 max_iterations: int = 400, dt: float = 0.1, damping: float = 1e-6):
        import mink

        from scp_wbc.robot.check import arm_mujoco_model, qpos_indices

        self.robot = robot
        self.model = arm_mujoco_model(robot)
        self.idx = qpos_indices(self.model, robot)
        self.pos_tol, self.ori_tol = float(pos_tol), float(np.radians(ori_tol_deg))
        self.max_iterations, self.dt, self.damping = int(max_iterations), float(dt), float(damping)
        self.configuration = mink.Configuration(self.model)
        self.task = mink.FrameTask(robot.tool_frame, "site", position_cost=1.0, orientation_cost=1.0)
        self.limits = [mink.ConfigurationLimit(self.model)]

    def solve(self, target: np.ndarray, q0: np.ndarray | None = None) -> IKResult:
        """Tool pose ``target`` (4x4, world) from ``q0`` (default ``robot.q_home``); no restarts."""
        import mink

        target = check_pose(target)
        q_full = np.zeros(self.model.nq)
        q_full[self.idx] = self.robot.q_home if q0 is None else np.asarray(q0, float)
        cfg = self.configuration
        cfg.update(q_full)
        self.task.set_target(mink.SE3.from_matrix(target))
        it = 0
        for it in range(1, self.max_iterations + 1):
            v = mink.solve_ik(cfg, [self.task], self.dt, solver="daqp", damping=self.damping, limits=self.limits)
            cfg.integrate_inplace(v, self.dt)
            err = self.task.compute_error(cfg)
            if np.linalg.norm(err[:3]) < self.pos_tol and np.linalg.norm(err[3:]) < self.ori_tol:
                break
        T = cfg.get_transform_frame_to_world(self.robot.tool_frame, "site").as_matrix()
        dp, da = pose_error(T, target)
        q = cfg.q[self.idx].copy()
        ok = dp <= 10 * self.pos_tol and da <= 10 * np.degrees(self.ori_tol) and self.robot.within_limits(q, 1e-6)
        return IKResult(q=q, pos_err=dp, ori_err_deg=da, iterations=it, success=bool(ok))


def reachable(robot: RobotModel, poses: np.ndarray, q0: np.ndarray | None = None, *,
              frame: str | None = None, chain: bool = True, pos_tol: float = 1e-3,
              ori_tol_deg: float = 0.5, restarts: int = 10, seed: int = 0) -> np.ndarray:
    """Which of ``poses`` ((N, 4, 4) world) the frame can reach within the joint limits.

    With ``chain`` each solve starts from the previous solution (a stroke's poses in order),
    falling back to ``q0`` after a failure. Returns a bool array (N,).
    """
    poses = np.asarray(poses, dtype=float)
    if poses.ndim == 2:
        poses = poses[None]
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise IKError(f"reachable: poses must have shape (N, 4, 4), got {poses.shape}")
    ik = PoseIK(robot, frame, pos_tol=pos_tol, ori_tol_deg=ori_tol_deg, restarts=restarts)
    start = robot.q_home if q0 is None else np.asarray(q0, float)
    out = np.zeros(len(poses), dtype=bool)
    q = start
    for i, T in enumerate(poses):
        res = ik.solve(T, q0=q, seed=seed + i)
        out[i] = res.success
        q = res.q if (chain and res.success) else start
    return out


def surface_tool_pose(surface: Any, x: float = 0.0, y: float = 0.0, height: float = 0.0,
                      tilt_deg: float = 0.0) -> np.ndarray:
    """Tool pose (4x4, world) over local surface point ``(x, y)`` at ``height`` (m) along the normal,
    tool z = -n, tool x along the surface's local x tangent, optionally tilted by ``tilt_deg``
    about the tool x axis (squeegee blade tilt)."""
    F = np.asarray(surface.frame(x, y), float).reshape(3, 3)
    p = np.asarray(surface.point(x, y), float).reshape(3)
    tx, ty, n = F[:, 0], F[:, 1], F[:, 2]
    R = np.column_stack([tx, -ty, -n])
    if tilt_deg:
        a = np.radians(tilt_deg)
        c, s = np.cos(a), np.sin(a)
        R = R @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p + height * n
    return T


def task_tilt_deg(task: Any) -> float:
    """Tool tilt about its x axis for a task (the squeegee's nominal blade angle, else 0), deg."""
    if getattr(getattr(task, "tool", None), "type", "") == "squeegee":
        return float(getattr(getattr(task, "contact", None), "nominal_angle_deg", 0.0) or 0.0)
    return 0.0


def approach_pose(robot: RobotModel, task: Any, height: float | None = None) -> np.ndarray:
    """Tool pose (4x4, world) ``height`` m (default ``task.approach.height``) above the task's approach
    point (``task.approach.xy``, local surface coordinates, default the centre), tool z = -normal."""
    surface = task.make_surface(robot.base_pose)
    approach = getattr(task, "approach", None)
    if height is None:
        height = float(getattr(approach, "height", 0.05))
    x, y = (float(v) for v in getattr(approach, "xy", (0.0, 0.0)))
    return surface_tool_pose(surface, x, y, float(height), task_tilt_deg(task))


def approach_configuration(robot: RobotModel, task: Any, height: float | None = None, *,
                           q0: np.ndarray | None = None, seed: int = 0) -> np.ndarray:
    """Configuration with the tool ``height`` m (default ``task.approach.height``) above the task's
    approach point, tool z along -normal (a squeegee tilted by ``task.contact.nominal_angle_deg``).

    ``task`` is a TaskConfig or a task name/path. The robot's tool must already be mounted
    (``scp_wbc.sim.tools.mount_tool(robot, task.tool)``). Starts from ``q0`` (default
    ``robot.q_home``). Raises :class:`IKError` if no configuration reaches the pose.
    """
    if isinstance(task, str) or hasattr(task, "__fspath__"):
        from scp_wbc.sim.task import load_task

        task = load_task(task)
    target = approach_pose(robot, task, height)
    res = solve_pose_ik(robot, target, q0=q0, seed=seed)
    if not res.success:
        raise IKError(f"robot '{robot.name}' cannot reach the approach pose of task "
                      f"'{getattr(task, 'name', '?')}' (tool at {np.round(target[:3, 3], 3).tolist()} m): "
                      f"closest {res.pos_err * 1e3:.1f} mm, {res.ori_err_deg:.1f} deg")
    return res.q
