"""URDF preparation shared by Pinocchio and MuJoCo.

One function turns a user's URDF into the file both engines read: ``package://`` URIs are
resolved to absolute paths, meshes MuJoCo cannot read (``.dae``) are replaced by the link's
collision mesh or dropped, and locked joints become fixed joints at their locked value.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from scp_wbc.config import ConfigError

log = logging.getLogger(__name__)

MUJOCO_MESH_SUFFIXES = (".stl", ".obj", ".msh")


class UrdfError(ConfigError):
    """The URDF is missing, malformed, or names something that does not exist."""


def package_share_dirs() -> list[Path]:
    """Folders searched for ``package://NAME/...``: example-robot-data's share folder and its parent."""
    dirs: list[Path] = []
    try:
        import cmeel  # noqa: F401  (cmeel installs example-robot-data under cmeel.prefix)
        import sys

        for p in sys.path:
            share = Path(p) / "cmeel.prefix" / "share"
            if share.is_dir():
                dirs.append(share)
    except ImportError:  # pragma: no cover - cmeel is a dependency of pin
        pass
    return dirs


def example_robot_data_dir() -> Path:
    """Root of example-robot-data's robots (``.../share/example-robot-data/robots``)."""
    for share in package_share_dirs():
        d = share / "example-robot-data" / "robots"
        if d.is_dir():
            return d
    raise UrdfError("example-robot-data is not installed (no share/example-robot-data/robots found)")


def resolve_uri(uri: str, urdf_dir: Path, extra_dirs: list[Path] | None = None) -> Path:
    """Absolute path of a mesh ``filename`` (``package://``, ``file://`` or relative)."""
    if uri.startswith("package://"):
        rest = uri[len("package://"):]
        for base in [*(extra_dirs or []), *package_share_dirs()]:
            cand = base / rest
            if cand.exists():
                return cand.resolve()
        # ROS-style packages next to the URDF: package://pkg/meshes/x.stl -> <urdf_dir>/../meshes/x.stl
        parts = Path(rest).parts
        for k in range(1, len(parts)):
            cand = urdf_dir.parent / Path(*parts[k:])
            if cand.exists():
                return cand.resolve()
        return Path(rest)
    if uri.startswith("file://"):
        return Path(uri[len("file://"):])
    p = Path(uri)
    return p if p.is_absolute() else (urdf_dir / p).resolve()


def _origin_matrix(el: ET.Element | None) -> np.ndarray:
    T = np.eye(4)
    if el is None:
        return T
    xyz = [float(v) for v in el.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in el.get("rpy", "0 0 0").split()]
    from scipy.spatial.transform import Rotation

    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    T[:3, 3] = xyz
    return T


def _set_origin(el: ET.Element, T: np.ndarray) -> None:
    from scipy.spatial.transform import Rotation

    origin = el.find("origin")
    if origin is None:
        origin = ET.SubElement(el, "origin")
    rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")
    origin.set("xyz", " ".join(f"{v:.12g}" for v in T[:3, 3]))
    origin.set("rpy", " ".join(f"{v:.12g}" for v in rpy))


def prepare_urdf(urdf_path: Path, locked: dict[str, float] | None = None,
                 cache_dir: Path | None = None) -> Path:
    """Write the engine-ready copy of ``urdf_path`` and return its path.

    Args:
        urdf_path: the user's URDF.
        locked: joint name -> value (rad or m); these joints become fixed at that value.
        cache_dir: where to write (default: ``$TMPDIR/scp_wbc_urdf``). The file name carries a
            hash of the inputs, so repeated calls reuse it.

    Raises:
        UrdfError: file missing, XML invalid, a locked joint not in the URDF.
    """
    urdf_path = Path(urdf_path)
    if not urdf_path.is_file():
        raise UrdfError(f"URDF not found: {urdf_path}")
    try:
        tree = ET.parse(urdf_path)
    except ET.ParseError as exc:
        raise UrdfError(f"{urdf_path}: not a valid URDF/XML file ({exc})") from exc
    root = tree.getroot()
    if root.tag != "robot":
        raise UrdfError(f"{urdf_path}: root element is <{root.tag}>, expected <robot>")
    locked = dict(locked or {})
    urdf_dir = urdf_path.parent.resolve()
    joints = {j.get("name"): j for j in root.findall("joint")}
    for name, value in locked.items():
        j = joints.get(name)
        if j is None:
            raise UrdfError(f"{urdf_path}: locked joint '{name}' not found; joints are {sorted(joints)}")
        jtype = j.get("type")
        axis_el = j.find("axis")
        axis = np.array([float(v) for v in (axis_el.get("xyz") if axis_el is not None else "1 0 0").split()])
        axis = axis / np.linalg.norm(axis)
        T = _origin_matrix(j.find("origin"))
        M = np.eye(4)
        if jtype in ("revolute", "continuous"):
            from scipy.spatial.transform import Rotation

            M[:3, :3] = Rotation.from_rotvec(axis * value).as_matrix()
        elif jtype == "prismatic":
            M[:3, 3] = axis * value
        else:
            raise UrdfError(f"{urdf_path}: cannot lock joint '{name}' of type {jtype}")
        _set_origin(j, T @ M)
        j.set("type", "fixed")
        for tag in ("axis", "limit", "mimic", "dynamics", "safety_controller", "calibration"):
            for sub in j.findall(tag):
                j.remove(sub)
    # mimic joints of a locked joint would dangle: drop mimic tags pointing at locked joints
    for j in root.findall("joint"):
        for mim in j.findall("mimic"):
            if mim.get("joint") in locked:
                j.remove(mim)
    for link in root.findall("link"):
        collision_meshes = [resolve_uri(m.get("filename", ""), urdf_dir)
                            for m in link.findall("collision/geometry/mesh")]
        for kind in ("visual", "collision"):
            for el in list(link.findall(kind)):
                mesh = el.find("geometry/mesh")
                if mesh is None:
                    continue
                path = resolve_uri(mesh.get("filename", ""), urdf_dir)
                if path.suffix.lower() not in MUJOCO_MESH_SUFFIXES:
                    alt = next((c for c in collision_meshes if c.exists()
                                and c.suffix.lower() in MUJOCO_MESH_SUFFIXES), None)
                    if kind == "visual" and alt is not None:
                        log.debug("%s: visual %s replaced by collision mesh %s", link.get("name"), path.name, alt.name)
                        path = alt
                    else:
                        log.info("%s: dropping %s mesh %s (format not readable by MuJoCo)",
                                    link.get("name"), kind, path)
                        link.remove(el)
                        continue
                if not path.exists():
                    raise UrdfError(f"{urdf_path}: mesh of link '{link.get('name')}' not found: {mesh.get('filename')}")
                mesh.set("filename", str(path))
    text = ET.tostring(root, encoding="unicode")
    digest = hashlib.sha1((str(urdf_path.resolve()) + text).encode()).hexdigest()[:12]
    out_dir = Path(cache_dir) if cache_dir else Path(tempfile.gettempdir()) / "scp_wbc_urdf"
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / f"{urdf_path.stem}-{digest}.urdf"
    if not out.exists():
        # a temporary file of this process's own, renamed atomically: worker processes that
        # prepare the same URDF at once each write their copy and the last rename wins
        fd, tmp = tempfile.mkstemp(dir=out_dir, prefix=f".{out.stem}-", suffix=".tmp")
        try:
            with os.fdopen(fd, "w") as f:
                f.write('<?xml version="1.0"?>\n' + text)
            os.chmod(tmp, 0o644)  # mkstemp makes it owner-only; the copy is as readable as before
            os.replace(tmp, out)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    return out


def deg(x: float) -> float:
    """Degrees -> radians (named so config code reads clearly)."""
    return math.radians(x)
