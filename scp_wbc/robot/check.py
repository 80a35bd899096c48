"""Validation of a robot configuration: frames, limits, Pinocchio vs MuJoCo agreement, reachability.

``scp-wbc robots check`` prints the report of :func:`check_robot`. The MuJoCo side loads the same
resolved URDF (``RobotModel.urdf_path``) with the root body placed at ``robot.base_pose``, and
carries one site per Pinocchio frame of interest so poses can be compared directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np
import pinocchio as pin

from scp_wbc.robot.model import RobotModel


@dataclass
class CheckLine:
    """One line of a check report: ``name`` passed or not, with a human-readable ``detail``.

    A line with ``warn_only`` reports a failure as WARN (informative, does not fail the report)."""

    name: str
    passed: bool
    detail: str
    warn_only: bool = False

    @property
    def status(self) -> str:
        return "PASS" if self.passed else ("WARN" if self.warn_only else "FAIL")

    @property
    def failed(self) -> bool:
        return not self.passed and not self.warn_only

    def __str__(self) -> str:
        return f"{self.status}  {self.name}: {self.detail}"


def _parent_joint(frame: pin.Frame) -> int:
    return frame.parentJoint if hasattr(frame, "parentJoint") else frame.parent


def arm_mujoco_model(robot: RobotModel, frames: Iterable[str] | None = None):
    """MuJoCo model of the robot's resolved URDF, root at ``robot.base_pose``, joint ranges from
    ``robot.q_min``/``q_max``, with a site named after each Pinocchio frame in ``frames`` (default:
    the tool frame) at its current placement (rebuild after ``robot.set_tool``).

    Returns ``mujoco.MjModel``. Frames attached to the universe are not supported (raise ValueError).
    """
    import mujoco

    from scp_wbc.quaternion import quat_from_matrix

    spec = mujoco.MjSpec.from_file(str(robot.urdf_path))
    base = np.asarray(robot.base_pose, float)
    if not np.allclose(base, np.eye(4)):
        for body in spec.worldbody.bodies:
            T = np.eye(4)
            T[:3, :3] = mujoco_quat_matrix(np.asarray(body.quat, float))
            T[:3, 3] = body.pos
            T = base @ T
            body.pos = T[:3, 3]
            body.quat = quat_from_matrix(T[:3, :3])
    for j, name in enumerate(robot.joint_names):  # the robot's limits (YAML overrides included)
        joint = spec.joint(name)
        if joint is None:
            raise ValueError(f"MuJoCo reads no joint '{name}' from {robot.urdf_path.name}")
        joint.range = [float(robot.q_min[j]), float(robot.q_max[j])]
    # body of each joint, by joint name (the URDF importer names joints and bodies as the URDF does)
    probe = spec.compile()
    joint_body = {probe.joint(j).name: probe.body(probe.jnt_bodyid[j]).name for j in range(probe.njnt)}
    for name in (robot.tool_frame,) if frames is None else frames:
        f = robot.model.frames[robot.frame_id(name)]
        jid = _parent_joint(f)
        if jid == 0:
            raise ValueError(f"frame '{name}' is attached to the world, not to an arm joint")
        body = spec.body(joint_body[robot.model.names[jid]])
        site = body.add_site()
        site.name = name
        site.pos = f.placement.translation
        site.quat = quat_from_matrix(f.placement.rotation)
    return spec.compile()


def mujoco_quat_matrix(q: np.ndarray) -> np.ndarray:
    """3x3 rotation of a MuJoCo (w, x, y, z) quaternion."""
    from scp_wbc.quaternion import quat_to_matrix

    n = np.linalg.norm(q)
    return quat_to_matrix(q / n) if n > 0 else np.eye(3)


def qpos_indices(mj_model, robot: RobotModel) -> np.ndarray:
    """qpos addresses of the robot's arm joints in ``mj_model`` (arm order). Raises ValueError."""
    idx = []
    for name in robot.joint_names:
        jid = mj_model.joint(name).id if name in _joint_names(mj_model) else -1
        if jid < 0:
            raise ValueError(f"MuJoCo model has no joint '{name}' (joints: {_joint_names(mj_model)})")
        idx.append(mj_model.jnt_qposadr[jid])
    return np.asarray(idx, dtype=int)


def _joint_names(mj_model) -> list[str]:
    return [mj_model.joint(j).name for j in range(mj_model.njnt)]


def check_limits(robot: RobotModel) -> CheckLine:
    """Position limits finite with lower < upper; velocity, effort, acceleration finite and > 0."""
    problems = []
    if not (np.all(np.isfinite(robot.q_min)) and np.all(np.isfinite(robot.q_max))):
        problems.append("position limits not finite")
    elif np.any(robot.q_min >= robot.q_max):
        problems.append("lower >= upper for " + str([robot.joint_names[i] for i in np.where(robot.q_min >= robot.q_max)[0]]))
    for key, arr in (("velocity", robot.v_max), ("effort", robot.tau_max), ("acceleration", robot.a_max)):
        if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            problems.append(f"{key} limits must be finite and > 0")
    if not robot.within_limits(robot.q_home):
        problems.append("q_home outside the position limits")
    detail = "; ".join(problems) if problems else (
        f"{robot.n} joints, position {np.degrees(robot.q_max - robot.q_min).min():.0f}-"
        f"{np.degrees(robot.q_max - robot.q_min).max():.0f} deg ranges, velocity <= {robot.v_max.max():.2f} rad/s, "
        f"effort <= {robot.tau_max.max():.0f} N m")
    narrowed = np.flatnonzero((robot.work_min > robot.q_min) | (robot.work_max < robot.q_max))
    if not problems and len(narrowed):
        detail += "; working range " + ", ".join(
            f"{robot.joint_names[j]} [{robot.work_min[j]:.2f}, {robot.work_max[j]:.2f}] rad" for j in narrowed)
    return CheckLine("limits", not problems, detail)


def check_frames(robot: RobotModel, frames: Iterable[str] = ()) -> CheckLine:
    """The flange, tool and any extra frames exist and hang on an arm joint."""
    missing = [f for f in (robot.flange_frame, robot.tool_frame, *frames) if not robot.model.existFrame(f)]
    if missing:
        return CheckLine("frames", False, f"missing frames {missing}")
    f = robot.model.frames[robot.frame_id(robot.flange_frame)]
    jid = _parent_joint(f)
    if jid == 0:
        return CheckLine("frames", False, f"flange '{robot.flange_frame}' is not moved by any arm joint")
    return CheckLine("frames", True, f"flange '{robot.flange_frame}' on joint '{robot.model.names[jid]}', "
                                     f"tool frame '{robot.tool_frame}'")


def check_mujoco_agreement(robot: RobotModel, n_samples: int = 20, seed: int = 0,
                           fk_tol: float = 1e-9, mass_tol: float = 1e-6, gravity_tol: float = 1e-6) -> list[CheckLine]:
    """Compare Pinocchio and MuJoCo on random configurations: joint-body and tool poses (m),
    total mass (kg) and gravity torques (N m)."""
    import mujoco

    try:
        mj = arm_mujoco_model(robot)
        idx = qpos_indices(mj, robot)
    except (ValueError, RuntimeError, KeyError) as exc:
        return [CheckLine("mujoco", False, f"MuJoCo cannot load {robot.urdf_path.name}: {exc}")]
    lines = [CheckLine("mujoco", mj.nu >= 0 and len(idx) == robot.n,
                       f"MuJoCo reads the URDF: {mj.njnt} joints, {mj.nbody - 1} bodies")]
    d = mujoco.MjData(mj)
    rng = np.random.default_rng(seed)
    site = mj.site(robot.tool_frame).id
    bodies = []  # (pin joint id, MuJoCo body id)
    names = _joint_names(mj)
    for j in range(1, robot.model.njoints):
        name = robot.model.names[j]
        if name in names:
            bodies.append((j, mj.jnt_bodyid[mj.joint(name).id]))
    fk_err = 0.0
    g_err = 0.0
    g_scale = 1.0
    for _ in range(n_samples):
        q = robot.random_configuration(rng, margin=0.0)
        d.qpos[:] = 0.0
        d.qpos[idx] = q
        d.qvel[:] = 0.0
        mujoco.mj_forward(mj, d)
        pin.forwardKinematics(robot.model, robot.data, q)
        for j, b in bodies:
            M = robot.data.oMi[j]
            fk_err = max(fk_err, np.abs(M.translation - d.xpos[b]).max(),
                         np.abs(M.rotation - d.xmat[b].reshape(3, 3)).max())
        T = robot.frame_pose(q)
        fk_err = max(fk_err, np.abs(T[:3, 3] - d.site_xpos[site]).max(),
                     np.abs(T[:3, :3] - d.site_xmat[site].reshape(3, 3)).max())
        g_pin = robot.gravity(q)
        g_err = max(g_err, np.abs(g_pin - d.qfrc_bias[idx]).max())
        g_scale = max(g_scale, np.abs(g_pin).max())
    lines.append(CheckLine("fk", fk_err <= fk_tol,
                           f"Pinocchio vs MuJoCo body and tool poses: max error {fk_err:.1e} (tolerance {fk_tol:.0e} m) "
                           f"over {n_samples} configurations"))
    m_pin = float(pin.computeTotalMass(robot.model))
    m_mj = float(np.sum(mj.body_mass[1:]))
    lines.append(CheckLine("mass", abs(m_pin - m_mj) <= mass_tol * max(1.0, m_pin),
                           f"Pinocchio {m_pin:.4f} kg, MuJoCo {m_mj:.4f} kg (moving links)"))
    lines.append(CheckLine("gravity", g_err <= gravity_tol * g_scale,
                           f"gravity torques: max difference {g_err:.1e} N m (largest torque {g_scale:.1f} N m)"))
    return lines


def check_reachability(robot: RobotModel, task: Any, grid: int = 3, margin: float = 0.05,
                       seed: int = 0, mount: bool = True) -> CheckLine:
    """Whether the tool reaches the task's approach pose and a ``grid`` x ``grid`` set of surface
    points (``margin`` m inside the border) with tool z = -normal. With ``mount`` the task's tool is
    mounted on ``robot`` first (replacing its tool), else the robot's current tool is used."""
    from scp_wbc.robot.ik import IKError, approach_pose, reachable, surface_tool_pose, task_tilt_deg

    name = getattr(task, "name", "task")
    if mount:
        from scp_wbc.sim.tools import mount_tool

        mount_tool(robot, task.tool)
    try:
        surface = task.make_surface(robot.base_pose)
    except Exception as exc:  # a task that cannot build its surface is a failed check, not a crash
        return CheckLine(f"reach {name}", False, f"cannot build the surface: {exc}")
    a, b = surface.size
    xs = np.linspace(-a / 2 + margin, a / 2 - margin, grid) if grid > 1 else np.zeros(1)
    ys = np.linspace(-b / 2 + margin, b / 2 - margin, grid) if grid > 1 else np.zeros(1)
    tilt = task_tilt_deg(task)
    poses = [approach_pose(robot, task)]
    xy = [(float(x), float(y)) for x in xs for y in ys]
    poses += [surface_tool_pose(surface, x, y, 0.0, tilt) for x, y in xy]
    try:
        ok = reachable(robot, np.stack(poses), seed=seed)
    except IKError as exc:
        return CheckLine(f"reach {name}", False, str(exc))
    detail = (f"approach pose {'reached' if ok[0] else 'NOT reached'}; surface points reached "
              f"{int(ok[1:].sum())}/{len(ok) - 1} ({grid}x{grid} grid, {margin * 100:.0f} cm inside the border, "
              f"tool {getattr(getattr(task, 'tool', None), 'type', '?')})")
    missed = [xy[i] for i in np.where(~ok[1:])[0]]
    if missed:
        detail += "; unreachable local (x, y) m: " + ", ".join(f"({x:+.2f}, {y:+.2f})" for x, y in missed)
    return CheckLine(f"reach {name}", bool(ok.all()), detail)


def check_robot(robot: RobotModel, n_samples: int = 20, seed: int = 0, tasks: Iterable[Any] = ()) -> list[CheckLine]:
    """Full report for ``scp-wbc robots check``: frames, limits, MuJoCo agreement, and (as WARN
    lines) whether each task's surface region is reachable with the task's tool."""
    lines = [check_frames(robot), check_limits(robot)]
    lines += check_mujoco_agreement(robot, n_samples=n_samples, seed=seed)
    for task in tasks:
        line = check_reachability(robot, task, seed=seed)
        line.warn_only = True  # a task placed out of reach is a property of the task, not of the robot
        lines.append(line)
    return lines
