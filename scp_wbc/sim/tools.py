"""Wiping tools mounted at the flange: a compliant sponge and a squeegee with a rubber lip.

Geometry in the flange frame (z out of the flange): a cylindrical handle from z = 0 to
``handle_length``, then the tool head. The tool frame ("tool", same orientation as the flange)
sits at the contact point: the sponge face centre or the blade edge centre.

Compliance is modelled with spring-loaded slide joints (physical springs, so the force-
compression law does not depend on the arm's configuration):

* sponge: the pad slides along the tool z-axis on one joint with stiffness ``stiffness`` N/m
  and travel ``travel`` m; the pad-surface contact itself is stiff.
* squeegee: the rubber lip is split into ``segments`` capsules along the blade (tool x-axis),
  each on its own slide joint (total stiffness ``stiffness`` N/m), so a straight blade can
  conform to a curved panel. The end segments tell whether both blade ends touch.

:func:`tool_offset` and :func:`tool_inertia` give the controller model the same tool
(``RobotModel.set_tool``); the moving parts are lumped at their rest position.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from scp_wbc.config import ConfigError, check_range


@dataclass
class SpongeSpec:
    """Sponge pad: ``size`` (x, y) m, ``thickness`` m, compliant travel and spring.

    The foam force for a compression ``d`` (m) is ``k (d + r) + k3 (d + r)^3`` N with
    ``k = stiffness``, ``k3 = stiffness_cubic`` and ``r = preload / k`` (stiffening like real
    foam: about 5 N at 4 mm, 30 N at 15 mm with the defaults; see :func:`sponge_force`). The
    cubic term needs MuJoCo >= 3.4 (polynomial joint stiffness); with older versions the pad
    uses the linear spring with the same force at 10 mm. ``tilt_stiffness`` scales the pad's
    rotational springs relative to a uniform foam layer (0: the pad cannot tilt).
    """

    size: tuple[float, float] = (0.10, 0.07)
    thickness: float = 0.03
    pad_mass: float = 0.03
    stiffness: float = 987.0
    stiffness_cubic: float = 4.0e6
    damping: float = 12.0
    preload: float = 0.5
    travel: float = 0.02
    tilt_stiffness: float = 1.0
    solref: tuple[float, float] = (0.004, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.95, 0.99, 0.001, 0.5, 2.0)

    def validate(self, source: str) -> None:
        check_range(source, "tool.sponge.tilt_stiffness", self.tilt_stiffness, 0.0, 100.0)
        for i, s in enumerate(self.size):
            check_range(source, f"tool.sponge.size[{i}]", s, 0.01, 0.5)
        check_range(source, "tool.sponge.thickness", self.thickness, 0.005, 0.2)
        check_range(source, "tool.sponge.pad_mass", self.pad_mass, 1e-3, 2.0)
        check_range(source, "tool.sponge.stiffness", self.stiffness, 50.0, 1e6)
        check_range(source, "tool.sponge.stiffness_cubic", self.stiffness_cubic, 0.0, 1e10)
        check_range(source, "tool.sponge.damping", self.damping, 0.0, 1e4)
        check_range(source, "tool.sponge.preload", self.preload, 0.0, 100.0)
        check_range(source, "tool.sponge.travel", self.travel, 1e-3, self.thickness)
        check_range(source, "tool.sponge.solref[0]", self.solref[0], 0.002, 1.0)
        check_range(source, "tool.sponge.solref[1]", self.solref[1], 0.1, 10.0)
        _check_solimp(source, "tool.sponge.solimp", self.solimp)


@dataclass
class SqueegeeSpec:
    """Squeegee blade: rigid holder plus a segmented rubber lip (edge along tool x)."""

    blade_length: float = 0.22
    blade_width: float = 0.008
    blade_height: float = 0.05
    segments: int = 5
    segment_mass: float = 0.01
    stiffness: float = 3000.0
    damping: float = 20.0
    preload: float = 0.5
    travel: float = 0.012
    end_zone: float = 0.2
    solref: tuple[float, float] = (0.004, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.95, 0.99, 0.001, 0.5, 2.0)

    def validate(self, source: str) -> None:
        check_range(source, "tool.squeegee.blade_length", self.blade_length, 0.05, 0.6)
        check_range(source, "tool.squeegee.blade_width", self.blade_width, 0.002, 0.05)
        check_range(source, "tool.squeegee.blade_height", self.blade_height, 0.01, 0.2)
        check_range(source, "tool.squeegee.segments", self.segments, 2, 20)
        check_range(source, "tool.squeegee.segment_mass", self.segment_mass, 1e-3, 1.0)
        check_range(source, "tool.squeegee.stiffness", self.stiffness, 50.0, 1e6)
        check_range(source, "tool.squeegee.damping", self.damping, 0.0, 1e4)
        check_range(source, "tool.squeegee.preload", self.preload, 0.0, 100.0)
        check_range(source, "tool.squeegee.travel", self.travel, 1e-3, 0.05)
        check_range(source, "tool.squeegee.end_zone", self.end_zone, 0.05, 0.5)
        check_range(source, "tool.squeegee.solref[0]", self.solref[0], 0.002, 1.0)
        check_range(source, "tool.squeegee.solref[1]", self.solref[1], 0.1, 10.0)
        _check_solimp(source, "tool.squeegee.solimp", self.solimp)
        if self.blade_length / self.segments <= self.blade_width:
            raise ConfigError(f"{source}: key 'tool.squeegee.segments': each segment must be longer than "
                              f"the blade width ({self.blade_length / self.segments:.4f} m <= {self.blade_width} m)")


def sponge_force(spec: SpongeSpec, compression) -> np.ndarray:
    """Foam force (N) of the sponge at ``compression`` (m, >= 0), preload included."""
    x = np.asarray(compression, float) + spec.preload / spec.stiffness
    return spec.stiffness * x + spec.stiffness_cubic * x**3


def _check_solimp(source: str, key: str, s) -> None:
    if not (0.0 < s[0] <= s[1] < 1.0) or s[2] <= 0 or not (0 < s[3] < 1) or s[4] < 1:
        raise ConfigError(f"{source}: key '{key}': expected [dmin, dmax, width, midpoint, power] with "
                          f"0 < dmin <= dmax < 1, width > 0, 0 < midpoint < 1, power >= 1; got {list(s)}")


@dataclass
class ToolSpec:
    """The ``tool:`` block of a task file.

    ``type``: sponge | squeegee; ``mass``: rigid part (handle and holder) in kg;
    ``handle_length``/``handle_radius`` m; ``friction``: sliding friction coefficient of the
    tool-surface contact. Only the section matching ``type`` is used.
    """

    type: Literal["sponge", "squeegee"] = "sponge"
    mass: float = 0.25
    handle_length: float = 0.06
    handle_radius: float = 0.02
    friction: float = 0.4
    sponge: SpongeSpec = field(default_factory=SpongeSpec)
    squeegee: SqueegeeSpec = field(default_factory=SqueegeeSpec)

    def validate(self, source: str) -> None:
        check_range(source, "tool.mass", self.mass, 0.0, 10.0)
        check_range(source, "tool.handle_length", self.handle_length, 0.0, 0.5)
        check_range(source, "tool.handle_radius", self.handle_radius, 0.005, 0.1)
        check_range(source, "tool.friction", self.friction, 0.0, 2.0)

    @property
    def head_height(self) -> float:
        """Length of the head below the handle (m): sponge thickness or blade height."""
        return self.sponge.thickness if self.type == "sponge" else self.squeegee.blade_height

    @property
    def length(self) -> float:
        """Flange to contact point along the flange z-axis (m)."""
        return self.handle_length + self.head_height


@dataclass
class Part:
    """A rigid piece of the tool: mass kg, CoM (3,) and principal inertia (3,) about the CoM in
    the flange frame (axes aligned with the flange)."""

    mass: float
    com: np.ndarray
    inertia_diag: np.ndarray


def _box_inertia(m: float, sx: float, sy: float, sz: float) -> np.ndarray:
    return m / 12.0 * np.array([sy**2 + sz**2, sx**2 + sz**2, sx**2 + sy**2])


def _cyl_inertia(m: float, r: float, h: float) -> np.ndarray:
    ixx = m * (3 * r**2 + h**2) / 12.0
    return np.array([ixx, ixx, 0.5 * m * r**2])


def tool_parts(spec: ToolSpec) -> dict[str, list[Part]]:
    """Rigid and moving parts of the tool at rest: ``{"rigid": [...], "moving": [...]}``."""
    L = spec.handle_length
    rigid: list[Part] = []
    moving: list[Part] = []
    if spec.type == "sponge":
        s = spec.sponge
        # the rigid mass: handle (40 %) and a backing plate under the pad (60 %)
        m_h, m_p = 0.4 * spec.mass, 0.6 * spec.mass
        plate = 0.004
        rigid.append(Part(m_h, np.array([0, 0, L / 2]), _cyl_inertia(m_h, spec.handle_radius, max(L, 1e-3))))
        rigid.append(Part(m_p, np.array([0, 0, L - plate / 2]), _box_inertia(m_p, s.size[0], s.size[1], plate)))
        moving.append(Part(s.pad_mass, np.array([0, 0, L + s.thickness / 2]),
                           _box_inertia(s.pad_mass, s.size[0], s.size[1], s.thickness)))
    else:
        q = spec.squeegee
        r = q.blade_width / 2
        holder_h = q.blade_height - 2 * r
        m_h, m_b = 0.4 * spec.mass, 0.6 * spec.mass
        rigid.append(Part(m_h, np.array([0, 0, L / 2]), _cyl_inertia(m_h, spec.handle_radius, max(L, 1e-3))))
        rigid.append(Part(m_b, np.array([0, 0, L + holder_h / 2]),
                          _box_inertia(m_b, q.blade_length, 3 * q.blade_width, holder_h)))
        seg = q.blade_length / q.segments
        for k in range(q.segments):
            x = -q.blade_length / 2 + (k + 0.5) * seg
            moving.append(Part(q.segment_mass, np.array([x, 0, spec.length - r]),
                               _box_inertia(q.segment_mass, seg, 2 * r, 2 * r)))
    return {"rigid": rigid, "moving": moving}


def combine(parts: list[Part]) -> Part:
    """Lump parts into one: total mass, CoM and the diagonal of the combined inertia about it
    (the off-diagonal terms vanish for the symmetric layouts used here)."""
    m = sum(p.mass for p in parts)
    if m <= 0:
        return Part(0.0, np.zeros(3), np.zeros(3))
    c = sum(p.mass * p.com for p in parts) / m
    inertia = np.zeros((3, 3))
    for p in parts:
        d = p.com - c
        inertia += np.diag(p.inertia_diag) + p.mass * (d @ d * np.eye(3) - np.outer(d, d))
    return Part(m, c, np.diag(inertia).copy())


def tool_offset(spec: ToolSpec) -> np.ndarray:
    """4x4 flange <- tool: a pure translation along the flange z-axis to the contact point."""
    T = np.eye(4)
    T[2, 3] = spec.length
    return T


def tool_inertia(spec: ToolSpec) -> Part:
    """Whole tool lumped as a rigid body (flange frame): what ``RobotModel.set_tool`` takes."""
    parts = tool_parts(spec)
    return combine(parts["rigid"] + parts["moving"])


def mount_tool(robot, spec: ToolSpec) -> None:
    """Give the controller's model the tool: ``robot.set_tool(offset, mass, com, inertia)``."""
    inertia = tool_inertia(spec)
    robot.set_tool(tool_offset(spec), inertia.mass, tuple(inertia.com), tuple(inertia.inertia_diag))


def blade_ends(spec: ToolSpec) -> np.ndarray:
    """(2, 3) blade end points on the edge in the tool frame (squeegee; sponge: face x-ends)."""
    half = (spec.squeegee.blade_length if spec.type == "squeegee" else spec.sponge.size[0]) / 2
    return np.array([[-half, 0.0, 0.0], [half, 0.0, 0.0]])
