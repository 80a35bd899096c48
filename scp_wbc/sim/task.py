"""Task files (``tasks/<name>.yaml``): surface, tool, contact targets, stains, controller gains.

Loaded strictly: an unknown key, a wrong type or an out-of-range value raises
:class:`TaskConfigError` naming the file, the key and what was expected.

The surface pose in a task file is relative to the robot base; with the base at the world
origin (the default of every robot file) it is the world pose. :meth:`TaskConfig.make_surface`
takes the robot's ``base_pose`` to place it in the world.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scp_wbc.config import ConfigError, check_range, from_dict, load_yaml
from scp_wbc.paths import resolve_task_file
from scp_wbc.sim.surfaces import Surface, SurfaceSpec, make_surface
from scp_wbc.sim.tools import ToolSpec


class TaskConfigError(ConfigError):
    """A task file is invalid."""


@dataclass
class ContactSpec:
    """Contact targets: ``force_ref`` N, acceptable ``force_band`` (lo, hi) N, ``over_force`` N
    (unsafe above), ``nominal_angle_deg`` (squeegee blade tilt from the surface normal, about
    the blade axis, towards the stroke direction) and ``angle_tol_deg``."""

    force_ref: float = 10.0
    force_band: tuple[float, float] = (5.0, 20.0)
    over_force: float = 40.0
    nominal_angle_deg: float = 0.0
    angle_tol_deg: float = 10.0

    def validate(self, source: str) -> None:
        lo, hi = self.force_band
        check_range(source, "contact.force_band[0]", lo, 0.0)
        check_range(source, "contact.force_band[1]", hi, lo)
        check_range(source, "contact.force_ref", self.force_ref, lo, hi)
        check_range(source, "contact.over_force", self.over_force, hi)
        check_range(source, "contact.nominal_angle_deg", self.nominal_angle_deg, -60.0, 60.0)
        check_range(source, "contact.angle_tol_deg", self.angle_tol_deg, 0.1, 90.0)


@dataclass
class ApproachSpec:
    """Start above the surface: ``height`` m along the normal at local ``(x, y)`` m."""

    height: float = 0.05
    xy: tuple[float, float] = (0.0, 0.0)

    def validate(self, source: str) -> None:
        check_range(source, "approach.height", self.height, 0.0, 0.5)


@dataclass
class EpisodeSpec:
    """Episode timing: ``time_budget`` s, policy and recording rates Hz."""

    time_budget: float = 60.0
    policy_hz: float = 10.0
    record_hz: float = 120.0

    def validate(self, source: str) -> None:
        check_range(source, "episode.time_budget", self.time_budget, 0.1, 3600.0)
        check_range(source, "episode.policy_hz", self.policy_hz, 0.1, 1000.0)
        check_range(source, "episode.record_hz", self.record_hz, 0.1, 1000.0)


from scp_wbc.sim.cameras import CAMERA_NAMES  # noqa: E402


@dataclass
class CameraSpec:
    """Rendered cameras: image ``size`` (h, w) px and ``names`` (subset of wrist, front, side).

    ``fovy_deg``: vertical field of view of the fixed cameras (the wrist camera has 20 deg more).
    ``framing``: distance of the fixed cameras from the surface centre, as the half-width of the
    view at that distance over the surface's larger side (1.1: the surface spans under half the
    image; 0.75: about two thirds, twice the pixels per stain). A policy is tied to the framing of
    its training images.
    """

    size: tuple[int, int] = (96, 96)
    names: list[str] = field(default_factory=lambda: list(CAMERA_NAMES))
    fovy_deg: float = 55.0
    framing: float = 1.1

    def validate(self, source: str) -> None:
        for i, s in enumerate(self.size):
            check_range(source, f"cameras.size[{i}]", s, 8, 2048)
        bad = [n for n in self.names if n not in CAMERA_NAMES]
        if bad or not self.names:
            raise TaskConfigError(f"{source}: key 'cameras.names': expected a non-empty subset of "
                                  f"{list(CAMERA_NAMES)}, got {self.names}")
        check_range(source, "cameras.fovy_deg", self.fovy_deg, 10.0, 120.0)
        check_range(source, "cameras.framing", self.framing, 0.3, 5.0)


@dataclass
class TaskConfig:
    """A task: surface, tool, contact targets, stains, controller, start and episode settings.

    ``stains`` is a :class:`scp_wbc.sim.stains.StainSpec`, ``controller`` a
    :class:`scp_wbc.control.config.ControllerConfig`, ``scp`` the task's settings of the SCP
    execution method, a :class:`scp_wbc.methods.scp.SCPConfig`, and ``acp`` those of the ACP
    baseline, a :class:`scp_wbc.methods.acp.ACPConfig` (each a plain mapping where that module is
    not available).
    """

    name: str
    surface: SurfaceSpec
    tool: ToolSpec = field(default_factory=ToolSpec)
    contact: ContactSpec = field(default_factory=ContactSpec)
    stains: Any = field(default_factory=dict)
    controller: Any = field(default_factory=dict)
    approach: ApproachSpec = field(default_factory=ApproachSpec)
    episode: EpisodeSpec = field(default_factory=EpisodeSpec)
    cameras: CameraSpec = field(default_factory=CameraSpec)
    scp: Any = field(default_factory=dict)
    acp: Any = field(default_factory=dict)
    description: str = ""

    source = ""  # file the task was read from (not a config field)

    def make_surface(self, base_pose: np.ndarray | None = None) -> Surface:
        """The task surface in the world: ``base_pose @ surface.pose`` (base_pose: world <- robot
        base, default identity)."""
        surf = make_surface(self.surface, self.source)
        if base_pose is not None:
            surf.pose = np.asarray(base_pose, float) @ surf.pose
        return surf


def _typed_section(module: str, cls_name: str, data: Any, source: str, key: str) -> Any:
    """Convert ``data`` with ``module.cls_name`` if that module exists, else keep the mapping."""
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name and module.startswith(exc.name):
            return dict(data or {})
        raise
    cls = getattr(mod, cls_name, None)
    if cls is None:
        return dict(data or {})
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise TaskConfigError(f"{source}: key '{key}': expected a mapping, got {data!r}")
    return from_dict(cls, data, source, prefix=key)


def task_from_dict(data: dict[str, Any], source: str = "", base_dir: Path | None = None) -> TaskConfig:
    """Build and validate a :class:`TaskConfig` from a mapping (as read from YAML)."""
    data = dict(data)
    if "name" not in data and source:
        data["name"] = Path(source).stem
    for key in ("stains", "controller", "scp", "acp"):
        if key in data and data[key] is not None and not isinstance(data[key], dict):
            raise TaskConfigError(f"{source}: key '{key}': expected a mapping, got {data[key]!r}")
    task = from_dict(TaskConfig, data, source)
    task.source = source
    task.surface.base_dir = base_dir
    task.stains = _typed_section("scp_wbc.sim.stains", "StainSpec", task.stains, source, "stains")
    task.controller = _typed_section("scp_wbc.control.config", "ControllerConfig", task.controller,
                                     source, "controller")
    task.scp = _typed_section("scp_wbc.methods.scp", "SCPConfig", task.scp, source, "scp")
    task.acp = _typed_section("scp_wbc.methods.acp", "ACPConfig", task.acp, source, "acp")
    if task.surface.type == "mesh":
        make_surface(task.surface, source)  # fail early on a missing or unreadable mesh file
    return task


def load_task(name_or_path: str | Path) -> TaskConfig:
    """Load ``tasks/<name>.yaml`` or a task YAML path.

    Raises:
        ConfigError: unknown task, missing file, unknown key, bad value, missing mesh file.
    """
    path = resolve_task_file(name_or_path)
    return task_from_dict(load_yaml(path), str(path), base_dir=path.parent)
