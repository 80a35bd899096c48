"""RobotModel: a URDF arm as a Pinocchio model with limits, a tool frame and helpers."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from scp_wbc.config import ConfigError, from_dict, load_yaml
from scp_wbc.paths import resolve_robot_file
from scp_wbc.robot.config import RobotConfig
from scp_wbc.robot.urdf import UrdfError, example_robot_data_dir, prepare_urdf

log = logging.getLogger(__name__)


class RobotConfigError(ConfigError):
    """A robot file or URDF does not describe a usable arm."""


@dataclass
class RobotModel:
    """An arm for control and simulation.

    The Pinocchio model holds only the arm joints (``nq == nv == n``); the base pose is baked
    into the first joint's placement, so every pose is expressed in the world frame. The same
    ``urdf_path`` is what the MuJoCo plant loads.
    """

    name: str
    urdf_path: Path
    model: pin.Model
    data: pin.Data
    joint_names: list[str]
    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    tau_max: np.ndarray
    a_max: np.ndarray
    damping: np.ndarray
    friction: np.ndarray
    q_home: np.ndarray
    base_pose: np.ndarray
    flange_frame: str
    locked: dict[str, float] = field(default_factory=dict)
    tool_frame: str = "tool"
    tool_offset: np.ndarray = field(default_factory=lambda: np.eye(4))
    tool_mass: float = 0.0
    working_lower: np.ndarray | None = None  # (n,) rad, the robot file's working range; None: -inf
    working_upper: np.ndarray | None = None  # (n,) rad; None: +inf

    @property
    def work_min(self) -> np.ndarray:
        """(n,) lower end (rad) of the range the controller and the IK keep each joint in: the
        position limit, raised by the robot file's ``limits.working_range``."""
        return self.q_min if self.working_lower is None else np.maximum(self.q_min, self.working_lower)

    @property
    def work_max(self) -> np.ndarray:
        """(n,) upper end (rad) of that range: the position limit, lowered by the working range."""
        return self.q_max if self.working_upper is None else np.minimum(self.q_max, self.working_upper)

    @property
    def n(self) -> int:
        """Number of arm joints."""
        return self.model.nv

    def frame_id(self, frame: str | None = None) -> int:
        name = self.tool_frame if frame is None else frame
        if not self.model.existFrame(name):
            raise RobotConfigError(f"robot '{self.name}': no frame '{name}'")
        return self.model.getFrameId(name)

    def set_tool(self, offset: np.ndarray, mass: float = 0.0, com=(0.0, 0.0, 0.0),
                 inertia_diag=(0.0, 0.0, 0.0)) -> None:
        """Mount a tool: frame ``tool`` = flange * ``offset`` (4x4); its inertia (kg, m, kg m^2,
        CoM and inertia in the flange frame) is added to the flange's body. Replaces any earlier tool."""
        offset = np.asarray(offset, dtype=float)
        if offset.shape != (4, 4) or not np.all(np.isfinite(offset)):
            raise ValueError("tool offset must be a finite 4x4 transform")
        fid = self.frame_id(self.flange_frame)
        flange = self.model.frames[fid]
        joint = flange.parentJoint if hasattr(flange, "parentJoint") else flange.parent
        if self.tool_mass > 0.0:  # remove the previous tool inertia
            self.model.inertias[joint] = self.model.inertias[joint] - self._tool_inertia
        inertia = pin.Inertia(float(mass), np.asarray(com, float), np.diag(np.asarray(inertia_diag, float)))
        inertia = inertia.se3Action(flange.placement)
        if mass > 0.0:
            self.model.inertias[joint] = self.model.inertias[joint] + inertia
        self._tool_inertia = inertia
        placement = flange.placement * pin.SE3(offset[:3, :3], offset[:3, 3])
        if self.model.existFrame(self.tool_frame):
            self.model.frames[self.model.getFrameId(self.tool_frame)].placement = placement
        else:
            self.model.addFrame(pin.Frame(self.tool_frame, joint, fid, placement, pin.FrameType.OP_FRAME))
        self.tool_offset = offset.copy()
        self.tool_mass = float(mass)
        self.data = self.model.createData()

    def frame_pose(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """World pose (4x4) of ``frame`` (default: the tool frame) at configuration ``q``."""
        fid = self.frame_id(frame)
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
        return pin.updateFramePlacement(self.model, self.data, fid).homogeneous

    def frame_jacobian(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """(6, n) Jacobian of ``frame`` in LOCAL_WORLD_ALIGNED, rows [linear; angular]."""
        fid = self.frame_id(frame)
        return pin.computeFrameJacobian(self.model, self.data, np.asarray(q, float), fid,
                                        pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques (N m) at ``q``."""
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, float)).copy()

    def within_limits(self, q: np.ndarray, tol: float = 0.0, working: bool = False) -> bool:
        """Whether ``q`` (rad) lies inside the position limits (``working``: the working range) +- ``tol``."""
        lo, hi = (self.work_min, self.work_max) if working else (self.q_min, self.q_max)
        q = np.asarray(q)
        return bool(np.all(q >= lo - tol) and np.all(q <= hi + tol))

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.1, working: bool = False) -> np.ndarray:
        """Uniform configuration inside the position limits (``working``: the working range) shrunk
        by ``margin`` rad (at most to the range's middle)."""
        lo, hi = (self.work_min, self.work_max) if working else (self.q_min, self.q_max)
        m = np.minimum(margin, 0.5 * (hi - lo))
        return rng.uniform(lo + m, hi - m)


def _working_range(ranges: dict[str, tuple[float, float]], joints: list[str], q_min: np.ndarray,
                   q_max: np.ndarray, source: str) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint working range (rad; +-inf where ``ranges`` does not name the joint), checked to
    overlap the position limits."""
    lo, hi = np.full(len(joints), -np.inf), np.full(len(joints), np.inf)
    for name, (a, b) in ranges.items():
        if name not in joints:
            raise RobotConfigError(f"{source}: key 'limits.working_range.{name}': not an arm joint; "
                                   f"arm joints are {joints}")
        j = joints.index(name)
        lo[j], hi[j] = a, b
        if max(a, q_min[j]) >= min(b, q_max[j]):
            raise RobotConfigError(f"{source}: key 'limits.working_range.{name}': [{a}, {b}] does not overlap "
                                   f"the joint's position limits [{q_min[j]:.4f}, {q_max[j]:.4f}] rad")
    return lo, hi


def _per_joint(value: float | list[float], n: int, key: str, source: str) -> np.ndarray:
    arr = np.full(n, float(value)) if np.isscalar(value) else np.asarray(value, float)
    if arr.shape != (n,):
        raise RobotConfigError(f"{source}: key '{key}': expected {n} values (one per arm joint), got {arr.size}")
    return arr


def _resolve_urdf(spec: str, yaml_dir: Path) -> Path:
    if spec.startswith("example-robot-data:"):
        return example_robot_data_dir() / spec.split(":", 1)[1]
    p = Path(spec)
    return p if p.is_absolute() else (yaml_dir / p).resolve()


def load_robot_config(path: str | Path) -> RobotConfig:
    """Read and validate a robot YAML file."""
    path = Path(path)
    cfg = from_dict(RobotConfig, load_yaml(path), str(path))
    if not cfg.name:
        cfg.name = path.stem
    return cfg


def build_robot(cfg: RobotConfig, source: str, yaml_dir: Path) -> RobotModel:
    """Build a RobotModel from a validated config (``yaml_dir`` resolves relative URDF paths)."""
    urdf = _resolve_urdf(cfg.urdf, yaml_dir)
    if not urdf.is_file():
        raise RobotConfigError(f"{source}: key 'urdf': URDF not found: {urdf}")
    resolved = prepare_urdf(urdf, cfg.locked)
    try:
        full = pin.buildModelFromUrdf(str(resolved))
    except (RuntimeError, ValueError) as exc:
        raise RobotConfigError(f"{source}: pinocchio cannot read {urdf}: {exc}") from exc
    actuated = [full.names[j] for j in range(1, full.njoints)]
    for j in range(1, full.njoints):
        if full.joints[j].nq != 1 or full.joints[j].nv != 1:
            raise RobotConfigError(f"{source}: joint '{full.names[j]}' has {full.joints[j].nq} DoF; "
                                   "only 1-DoF joints are supported (lock it or make it fixed)")
    joints = list(cfg.joints) if cfg.joints else actuated
    missing = [j for j in joints if j not in actuated]
    if missing:
        raise RobotConfigError(f"{source}: key 'joints': not movable joints of {urdf.name}: {missing}; "
                               f"movable joints are {actuated}")
    extra = [j for j in actuated if j not in joints]
    if extra:
        raise RobotConfigError(f"{source}: joints {extra} of {urdf.name} are neither in 'joints' nor in "
                               f"'locked' ({len(actuated)} movable joints in the URDF, {len(joints)} configured)")
    if joints != actuated:
        raise RobotConfigError(f"{source}: key 'joints': must list the joints in kinematic order {actuated}")
    model = full
    if not model.existFrame(cfg.flange_frame):
        frames = sorted({f.name for f in model.frames})
        raise RobotConfigError(f"{source}: key 'flange_frame': URDF {urdf.name} has no frame "
                               f"'{cfg.flange_frame}'; frames are {frames}")
    base = cfg.base.matrix()
    if not np.allclose(base, np.eye(4)):
        B = pin.SE3(base[:3, :3], base[:3, 3])
        for j in range(1, model.njoints):
            if model.parents[j] == 0:
                model.jointPlacements[j] = B * model.jointPlacements[j]
        for f in model.frames:
            parent = f.parentJoint if hasattr(f, "parentJoint") else f.parent
            if parent == 0 and f.name != "universe":
                f.placement = B * f.placement
    n = model.nv
    lim = cfg.limits
    q_min = np.asarray(lim.position_lower, float) if lim.position_lower else model.lowerPositionLimit.copy()
    q_max = np.asarray(lim.position_upper, float) if lim.position_upper else model.upperPositionLimit.copy()
    v_max = (np.asarray(lim.velocity, float) if lim.velocity else model.velocityLimit.copy()) * lim.velocity_scale
    tau_max = (np.asarray(lim.effort, float) if lim.effort else model.effortLimit.copy()) * lim.effort_scale
    a_max = np.asarray(lim.acceleration, float) if lim.acceleration else _per_joint(cfg.acceleration, n, "acceleration", source)
    for key, arr in (("limits.position", q_min), ("limits.position", q_max), ("limits.velocity", v_max),
                     ("limits.effort", tau_max), ("limits.acceleration", a_max)):
        if arr.shape != (n,):
            raise RobotConfigError(f"{source}: key '{key}': expected {n} values, got {arr.size}")
    if np.any(q_min >= q_max):
        raise RobotConfigError(f"{source}: joint position limits must satisfy lower < upper")
    for key, arr in (("velocity", v_max), ("effort", tau_max), ("acceleration", a_max)):
        if np.any(~np.isfinite(arr)) or np.any(arr <= 0):
            raise RobotConfigError(f"{source}: {key} limits must be finite and > 0 (got {arr.tolist()}); "
                                   "set them in the URDF or under 'limits:'")
    model.lowerPositionLimit[:] = q_min
    model.upperPositionLimit[:] = q_max
    model.velocityLimit[:] = v_max
    model.effortLimit[:] = tau_max
    model.armature[:] = _per_joint(cfg.armature, n, "armature", source)
    w_lo, w_hi = _working_range(lim.working_range, joints, q_min, q_max, source)
    work_min, work_max = np.maximum(q_min, w_lo), np.minimum(q_max, w_hi)
    q_home = np.asarray(cfg.q_home, float) if cfg.q_home is not None else 0.5 * (work_min + work_max)
    if q_home.shape != (n,):
        raise RobotConfigError(f"{source}: key 'q_home': expected {n} values, got {q_home.size}")
    if np.any(q_home < q_min) or np.any(q_home > q_max):
        raise RobotConfigError(f"{source}: key 'q_home': outside the joint limits")
    if np.any(q_home < work_min) or np.any(q_home > work_max):
        raise RobotConfigError(f"{source}: key 'q_home': outside 'limits.working_range'")
    robot = RobotModel(
        name=cfg.name, urdf_path=resolved, model=model, data=model.createData(), joint_names=joints,
        q_min=q_min, q_max=q_max, v_max=v_max, tau_max=tau_max, a_max=a_max,
        damping=_per_joint(cfg.damping, n, "damping", source),
        friction=_per_joint(cfg.friction, n, "friction", source),
        q_home=q_home, base_pose=base, flange_frame=cfg.flange_frame, locked=dict(cfg.locked),
        working_lower=w_lo, working_upper=w_hi,
    )
    robot.set_tool(np.eye(4))
    return robot


def load_robot(name_or_path: str | Path, ee_frame: str | None = None) -> RobotModel:
    """Load an arm.

    Args:
        name_or_path: a robot name in ``robots/`` (``"iiwa14"``, ``"panda"``), a robot YAML path,
            or a bare URDF path (then ``ee_frame`` is required and all movable joints are the arm).
        ee_frame: flange frame; for a YAML it overrides ``flange_frame``.

    Raises:
        RobotConfigError / UrdfError: with the file and what is wrong.
    """
    p = Path(name_or_path)
    if p.suffix.lower() == ".urdf":
        if ee_frame is None:
            raise RobotConfigError(f"{p}: a bare URDF needs an end-effector frame (ee_frame / --ee-frame)")
        if not p.is_file():
            raise UrdfError(f"URDF not found: {p}")
        cfg = RobotConfig(urdf=str(p.resolve()), flange_frame=ee_frame, name=p.stem)
        return build_robot(cfg, str(p), p.parent)
    yaml_path = resolve_robot_file(name_or_path)
    cfg = load_robot_config(yaml_path)
    if ee_frame is not None:
        cfg.flange_frame = ee_frame
    return build_robot(cfg, str(yaml_path), yaml_path.parent)
