"""Robot configuration files (``robots/<name>.yaml``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from scp_wbc.config import ConfigError, check_range


@dataclass
class PoseSpec:
    """A placement: translation (m) and roll-pitch-yaw (deg, fixed-axis x-y-z)."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def matrix(self):
        """4x4 homogeneous transform."""
        import numpy as np
        from scipy.spatial.transform import Rotation

        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("xyz", self.rpy_deg, degrees=True).as_matrix()
        T[:3, 3] = self.xyz
        return T


@dataclass
class LimitOverrides:
    """Optional overrides of the URDF limits (per joint lists, or scales).

    ``working_range`` maps joint names to ``[lower, upper]`` (rad): the range the controller and
    the IK keep that joint in (intersected with its position limits). The plant and the safety monitor keep
    the position limits. It holds an arm on one side of a singularity that lies inside its joint
    range, e.g. the iiwa's elbow (joint 4) short of its stretched pose at 0 rad, where the arm
    would otherwise pass through the singularity and fold the other way (the Panda's own joint 4
    limit does the same).
    """

    position_lower: list[float] | None = None
    position_upper: list[float] | None = None
    velocity: list[float] | None = None
    effort: list[float] | None = None
    acceleration: list[float] | None = None
    velocity_scale: float = 1.0
    effort_scale: float = 1.0
    working_range: dict[str, tuple[float, float]] = field(default_factory=dict)

    def validate(self, source: str) -> None:
        check_range(source, "limits.velocity_scale", self.velocity_scale, 1e-3, 1.0)
        check_range(source, "limits.effort_scale", self.effort_scale, 1e-3, 1.0)
        for joint, (lo, hi) in self.working_range.items():
            if not lo < hi:
                raise ConfigError(f"{source}: key 'limits.working_range.{joint}': expected [lower, upper] "
                                  f"(rad) with lower < upper, got [{lo}, {hi}]")


@dataclass
class RobotConfig:
    """What a robot YAML file holds.

    ``urdf`` is a path relative to the YAML file, an absolute path, or
    ``example-robot-data:<path inside its robots/ folder>``.
    """

    urdf: str
    flange_frame: str
    name: str = ""
    joints: list[str] | None = None
    locked: dict[str, float] = field(default_factory=dict)
    base: PoseSpec = field(default_factory=PoseSpec)
    q_home: list[float] | None = None
    damping: float | list[float] = 0.5
    friction: float | list[float] = 0.0
    acceleration: float | list[float] = 10.0
    armature: float | list[float] = 0.0
    limits: LimitOverrides = field(default_factory=LimitOverrides)
    description: str = ""

    def validate(self, source: str) -> None:
        if not self.urdf:
            raise ConfigError(f"{source}: key 'urdf': must name a URDF file")
        if not self.flange_frame:
            raise ConfigError(f"{source}: key 'flange_frame': must name a frame of the URDF")
