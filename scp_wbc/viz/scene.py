"""Meshcat scene of a wiping run: robot, surface, tool, stains and the pipeline's overlays.

All objects live under one root node (``scp``). :meth:`MeshcatScene.set_camera` shifts that root
so the camera looks at a chosen world point (meshcat's orbit camera always looks at the
origin), so node poses below the root are world poses.

The robot is drawn with Pinocchio's ``MeshcatVisualizer`` from the robot's resolved URDF,
built on the robot's own Pinocchio model (whose joint and link frames carry the base pose).
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass
from typing import Any

import numpy as np

from scp_wbc.robot.model import RobotModel

ROOT = "scp"


@dataclass
class SceneStyle:
    """Colours (RGB in [0, 1]) and sizes (m) of the scene."""

    background: tuple[float, float, float] = (0.58, 0.64, 0.72)
    surface: tuple[float, float, float] = (0.80, 0.82, 0.86)
    stain: tuple[float, float, float] = (0.10, 0.15, 0.75)
    tool: tuple[float, float, float] = (0.95, 0.80, 0.20)
    tool_handle: tuple[float, float, float] = (0.25, 0.25, 0.28)
    intents: tuple[float, float, float] = (1.0, 0.55, 0.0)
    mapped: tuple[float, float, float] = (0.58, 0.20, 0.80)
    path: tuple[float, float, float] = (0.10, 0.65, 0.25)
    force: tuple[float, float, float] = (0.90, 0.10, 0.10)
    point_size: float = 0.012
    triad_scale: float = 0.08
    force_scale: float = 0.01  # m of arrow per N
    stain_lift: float = 0.0015  # stain quads sit this far above the surface (m)
    stain_tile: int = 2  # stain cells per tile side (a tile is hidden once all its cells are clean)


def point_cloud(points: np.ndarray, color, size: float):
    """meshcat Points object: (N, 3) world points of one RGB colour, ``size`` m squares."""
    import meshcat.geometry as g

    pts = np.asarray(points, np.float32).reshape(-1, 3)
    colors = np.tile(np.asarray(color, np.float32).reshape(3, 1), (1, len(pts)))
    return g.Points(g.PointsGeometry(pts.T, color=colors), g.PointsMaterial(size=size))


def rgb_hex(color) -> int:
    """(r, g, b) in [0, 1] -> 0xRRGGBB."""
    r, g, b = (int(round(255 * float(np.clip(c, 0, 1)))) for c in color)
    return (r << 16) | (g << 8) | b


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else np.array([0.0, 0.0, 1.0])


def y_axis_to(direction: np.ndarray) -> np.ndarray:
    """3x3 rotation taking +y (three.js cylinder axis) to ``direction``."""
    d = _unit(np.asarray(direction, float))
    helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = _unit(np.cross(d, helper))
    z = np.cross(x, d)
    return np.column_stack([x, d, z])


def robot_visual_model(robot: RobotModel):
    """Pinocchio visual GeometryModel of the robot's resolved URDF built on ``robot.model``.

    Geometry is placed through the model's link frames, which already carry ``robot.base_pose``
    (also for the links fixed to the base), so the drawing matches the controller's kinematics."""
    import pinocchio as pin

    return pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL)


class StainTiles:
    """Stain cells grouped into square tiles of ``tile`` x ``tile`` cells, each a small mesh on the
    surface; a tile is shown while any of its cells is dirty.

    ``xs`` (nx,), ``ys`` (ny,) cell centres in surface-local coordinates (m); ``initial`` (nx, ny)
    bool stained cells at reset; ``cell_size`` m.
    """

    def __init__(self, surface: Any, xs: np.ndarray, ys: np.ndarray, initial: np.ndarray,
                 cell_size: float, tile: int = 2, lift: float = 0.0015):
        self.surface = surface
        self.xs, self.ys = np.asarray(xs, float), np.asarray(ys, float)
        self.initial = np.asarray(initial, bool)
        self.cell = float(cell_size)
        self.tile = max(1, int(tile))
        self.lift = float(lift)
        ti, tj = np.nonzero(self.initial)
        keys = sorted(set(zip((ti // self.tile).tolist(), (tj // self.tile).tolist())))
        self.keys: list[tuple[int, int]] = keys
        self.visible = np.ones(len(keys), bool)
        # tile index of every initially stained cell (-1 elsewhere), for vectorised visibility
        index = {k: n for n, k in enumerate(keys)}
        self.tile_of = np.full(self.initial.shape, -1, np.int64)
        self.tile_of[ti, tj] = [index[(i // self.tile, j // self.tile)] for i, j in zip(ti.tolist(), tj.tolist())]

    def name(self, k: int) -> str:
        i, j = self.keys[k]
        return f"t{i}_{j}"

    def mesh(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """World vertices (V, 3) and faces (F, 3) of tile ``k`` (its initially stained cells)."""
        ti, tj = self.keys[k]
        s = self.tile
        block = self.initial[ti * s:(ti + 1) * s, tj * s:(tj + 1) * s]
        ii, jj = np.nonzero(block)
        ii, jj = ii + ti * s, jj + tj * s
        h = self.cell / 2
        corners = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
        x = (self.xs[ii][:, None] + corners[None, :, 0]).ravel()
        y = (self.ys[jj][:, None] + corners[None, :, 1]).ravel()
        p = np.asarray(self.surface.point(x, y), float).reshape(-1, 3)
        n = np.asarray(self.surface.normal(x, y), float).reshape(-1, 3)
        verts = p + self.lift * n
        base = 4 * np.arange(len(ii))[:, None]
        faces = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]]).astype(np.int64)
        return verts, faces

    def visibility(self, dirty: np.ndarray) -> np.ndarray:
        """(K,) bool: tiles that still hold at least one dirty cell."""
        dirty = np.asarray(dirty, bool)
        if dirty.shape != self.initial.shape:
            raise ValueError(f"stain mask has shape {dirty.shape}, expected {self.initial.shape}")
        ids = self.tile_of[dirty & self.initial]
        return np.bincount(ids, minlength=len(self.keys)) > 0


class MeshcatScene:
    """A Meshcat scene for one robot and (optionally) one task.

    Args:
        robot: the arm to draw (its current tool offset places the tool geometry).
        zmq_url: connect to a running ``meshcat-server``; default: start one (a subprocess).
        visualizer: an existing ``meshcat.Visualizer`` (overrides ``zmq_url``).
        style: colours and sizes.
    """

    def __init__(self, robot: RobotModel, *, zmq_url: str | None = None, visualizer: Any = None,
                 style: SceneStyle | None = None):
        import meshcat
        from pinocchio.visualize import MeshcatVisualizer

        self.robot = robot
        self.style = style or SceneStyle()
        if visualizer is None:
            with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL
                visualizer = meshcat.Visualizer(zmq_url=zmq_url)
        self.vis = visualizer
        self.root = self.vis[ROOT]
        self.offset = np.zeros(3)
        self.camera: tuple[np.ndarray, np.ndarray] | None = None  # (eye, target) world, m
        self.surface = None
        self.stains: StainTiles | None = None
        self.tool_spec = None
        self._overlay_shown: dict[str, bool] = {}
        self.visual_model = robot_visual_model(robot)
        self.robot_viz = MeshcatVisualizer(robot.model, None, self.visual_model)
        self.robot_viz.initViewer(viewer=self.vis)
        self.robot_viz.loadViewerModel(rootNodeName=f"{ROOT}/robot")
        self.set_background(self.style.background)
        for node in ("/Grid", "/Axes"):
            self.vis[node].set_property("visible", False)
        self._draw_tool()
        self.show_robot(robot.q_home)

    # ------------------------------------------------------------------ basics
    @property
    def url(self) -> str:
        """Web address of the live viewer."""
        return self.vis.url()

    def set_background(self, color) -> None:
        c = [float(v) for v in color]
        self.vis["/Background"].set_property("top_color", c)
        self.vis["/Background"].set_property("bottom_color", c)

    def set_camera(self, eye, target) -> None:
        """Look from ``eye`` at ``target`` (world, m); the scene root is shifted by ``-target``."""
        eye, target = np.asarray(eye, float), np.asarray(target, float)
        self.offset = target.copy()
        self.camera = (eye.copy(), target.copy())
        T = np.eye(4)
        T[:3, 3] = -target
        self.root.set_transform(T)
        d = eye - target
        self.vis["/Cameras/default"].set_transform(np.eye(4))
        # the camera node is y-up: world (x, y, z) -> (x, z, -y)
        self.vis["/Cameras/default/rotated/<object>"].set_property("position", [float(d[0]), float(d[2]), float(-d[1])])

    def set_visible(self, part: str, visible: bool) -> None:
        """Show or hide a part of the scene: robot, tool, tool_frame, surface, stains, intents,
        mapped, path, force."""
        self.root[part].set_property("visible", bool(visible))

    def close(self) -> None:
        """Stop the meshcat server this scene started (if any)."""
        proc = getattr(self.vis.window, "server_proc", None)
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except Exception:  # pragma: no cover - a stuck server is killed
                proc.kill()

    def __enter__(self) -> "MeshcatScene":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def static_html(self) -> str:
        """Self-contained HTML of the current scene (and its animation, if set)."""
        return self.vis.static_html()

    def save_html(self, path) -> None:
        from pathlib import Path

        Path(path).write_text(self.static_html(), encoding="utf-8")

    # ------------------------------------------------------------------ robot and tool
    def geometry_transforms(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Node path (relative to the visualizer) -> 4x4 transform of every robot visual and the
        tool at configuration ``q`` (what :meth:`show_robot` sends)."""
        import pinocchio as pin
        from pinocchio.visualize.meshcat_visualizer import applyScalingOnHomegeneousTransform

        viz = self.robot_viz
        pin.forwardKinematics(viz.model, viz.data, np.asarray(q, float))
        pin.updateGeometryPlacements(viz.model, viz.data, viz.visual_model, viz.visual_data)
        out = {}
        for k, g in enumerate(viz.visual_model.geometryObjects):
            T = applyScalingOnHomegeneousTransform(viz.visual_data.oMg[k].homogeneous, g.meshScale)
            out[viz.getViewerNodeName(g, pin.GeometryType.VISUAL)] = T
        flange = self.robot.frame_pose(q, self.robot.flange_frame)
        out[f"{ROOT}/tool"] = flange
        out[f"{ROOT}/tool_frame"] = flange @ self.robot.tool_offset
        return out

    def show_robot(self, q: np.ndarray) -> None:
        """Place the robot, its tool and the tool-frame triad at ``q`` (rad)."""
        for path, T in self.geometry_transforms(q).items():
            self.vis[path].set_transform(T)

    def set_tool(self, tool_spec: Any) -> None:
        """Draw the tool of a task (``TaskConfig.tool``): handle plus sponge pad or squeegee blade."""
        self.tool_spec = tool_spec
        self._draw_tool()

    def _draw_tool(self) -> None:
        import meshcat.geometry as g

        node = self.root["tool"]
        node.delete()
        st = self.style
        spec = self.tool_spec
        mat_handle = g.MeshLambertMaterial(color=rgb_hex(st.tool_handle))
        mat_head = g.MeshLambertMaterial(color=rgb_hex(st.tool))

        def place(obj_node, xyz, axis_y_to=None):
            T = np.eye(4)
            if axis_y_to is not None:
                T[:3, :3] = y_axis_to(axis_y_to)
            T[:3, 3] = xyz
            obj_node.set_transform(T)

        if spec is None:  # a plain stick from the flange to the tool frame
            L = float(max(np.linalg.norm(self.robot.tool_offset[:3, 3]), 0.02))
            node["handle"].set_object(g.Cylinder(L, 0.015), mat_handle)
            place(node["handle"], self.robot.tool_offset[:3, 3] / 2, self.robot.tool_offset[:3, 3] + [0, 0, 1e-9])
        else:
            L = float(spec.handle_length)
            if L > 0:
                node["handle"].set_object(g.Cylinder(L, float(spec.handle_radius)), mat_handle)
                place(node["handle"], [0, 0, L / 2], [0, 0, 1])
            if spec.type == "sponge":
                s = spec.sponge
                node["pad"].set_object(g.Box([s.size[0], s.size[1], s.thickness]), mat_head)
                place(node["pad"], [0, 0, L + s.thickness / 2])
            else:
                q = spec.squeegee
                holder_h = q.blade_height - q.blade_width
                node["holder"].set_object(g.Box([q.blade_length, 3 * q.blade_width, holder_h]), mat_handle)
                place(node["holder"], [0, 0, L + holder_h / 2])
                node["blade"].set_object(g.Box([q.blade_length, q.blade_width, q.blade_width]), mat_head)
                place(node["blade"], [0, 0, L + holder_h + q.blade_width / 2])
        self.root["tool_frame"].set_object(g.triad(self.style.triad_scale))

    # ------------------------------------------------------------------ surface and stains
    def set_surface(self, surface: Any, resolution: float = 0.01) -> None:
        """Draw a task surface (``Surface.mesh`` world triangles)."""
        import meshcat.geometry as g

        verts, faces = surface.mesh(resolution)
        self.surface = surface
        mat = g.MeshLambertMaterial(color=rgb_hex(self.style.surface), side=2)  # double-sided
        self.root["surface"].set_object(g.TriangularMeshGeometry(np.asarray(verts, float), np.asarray(faces)), mat)

    def set_stains(self, stains: Any, surface: Any | None = None) -> StainTiles:
        """Draw the stains of a ``StainField``-like object (``xs``, ``ys``, ``initial``, ``dirty``,
        ``cell_size``) on ``surface`` (default: the surface last drawn)."""
        import meshcat.geometry as g

        surface = surface if surface is not None else self.surface
        if surface is None:
            raise ValueError("set_stains needs a surface: call set_surface first or pass surface=")
        self.root["stains"].delete()
        tiles = StainTiles(surface, stains.xs, stains.ys, stains.initial, stains.cell_size,
                           tile=self.style.stain_tile, lift=self.style.stain_lift)
        mat = g.MeshBasicMaterial(color=rgb_hex(self.style.stain), side=2)
        for k in range(len(tiles.keys)):
            v, f = tiles.mesh(k)
            self.root["stains"][tiles.name(k)].set_object(g.TriangularMeshGeometry(v, f), mat)
        self.stains = tiles
        self.update_stains(stains.dirty)
        return tiles

    def update_stains(self, dirty: np.ndarray) -> int:
        """Hide the tiles whose cells are all clean; returns how many tiles changed."""
        if self.stains is None:
            return 0
        vis = self.stains.visibility(dirty)
        changed = np.nonzero(vis != self.stains.visible)[0]
        for k in changed:
            self.root["stains"][self.stains.name(k)].set_property("visible", bool(vis[k]))
        self.stains.visible = vis
        return len(changed)

    # ------------------------------------------------------------------ overlays
    def _points(self, name: str, points, color) -> None:
        import meshcat.geometry as g

        node = self.root[name]
        pts = None if points is None else np.asarray(points, float).reshape(-1, 3)
        if pts is None or len(pts) == 0:
            if self._overlay_shown.get(name, False):
                node.set_property("visible", False)
                self._overlay_shown[name] = False
            return
        node.set_object(point_cloud(pts, color, self.style.point_size))
        if not self._overlay_shown.get(name, True):
            node.set_property("visible", True)
        self._overlay_shown[name] = True

    def set_intents(self, points) -> None:
        """Policy intents (N, 3) world positions (orange)."""
        self._points("intents", points, self.style.intents)

    def set_mapped(self, points) -> None:
        """Intents mapped onto the surface (N, 3) world (purple)."""
        self._points("mapped", points, self.style.mapped)

    def set_path(self, points) -> None:
        """DMP reference path (N, 3) world, drawn as a polyline."""
        import meshcat.geometry as g

        pts = None if points is None else np.asarray(points, float).reshape(-1, 3)
        if pts is None or len(pts) < 2:
            self.root["path"].delete()
            return
        self.root["path"].set_object(g.Line(g.PointsGeometry(pts.T), g.LineBasicMaterial(color=rgb_hex(self.style.path))))

    def set_force(self, origin, force) -> None:
        """Estimated contact force (N, world vector) drawn as a red rod from ``origin`` (m)."""
        import meshcat.geometry as g

        node = self.root["force"]
        f = np.asarray(force, float).reshape(3)
        mag = float(np.linalg.norm(f))
        if "force" not in self._overlay_shown:
            node["rod"].set_object(g.Cylinder(1.0, 0.004), g.MeshBasicMaterial(color=rgb_hex(self.style.force)))
            self._overlay_shown["force"] = True
        T, length = force_transform(origin, f, self.style.force_scale)
        node.set_transform(T)
        node["rod"].set_transform(rod_matrix(length))
        node.set_property("visible", mag > 1e-6)


def rod_matrix(length: float) -> np.ndarray:
    """Transform of a unit cylinder (axis +y, centred) into a rod from 0 to ``length`` along +y."""
    T = np.eye(4)
    T[1, 1] = length
    T[1, 3] = length / 2
    return T


def force_transform(origin, force: np.ndarray, scale: float) -> tuple[np.ndarray, float]:
    """Pose of the force rod's node (+y along the force, at ``origin``) and its length (m)."""
    T = np.eye(4)
    T[:3, :3] = y_axis_to(force if np.linalg.norm(force) > 1e-9 else np.array([0.0, 0.0, 1.0]))
    T[:3, 3] = np.asarray(origin, float).reshape(3)
    return T, max(float(np.linalg.norm(force)) * scale, 1e-4)


def scene_for_task(robot: RobotModel, task: Any, *, q: np.ndarray | None = None, stains: Any = None,
                   zmq_url: str | None = None, style: SceneStyle | None = None) -> MeshcatScene:
    """A scene with the robot (tool of ``task`` drawn), the task surface and optional stains,
    viewed from the front-left."""
    scene = MeshcatScene(robot, zmq_url=zmq_url, style=style)
    surface = task.make_surface(robot.base_pose)
    scene.set_surface(surface)
    scene.set_tool(task.tool)
    if stains is not None:
        scene.set_stains(stains, surface)
    scene.show_robot(robot.q_home if q is None else q)
    centre = 0.5 * (np.asarray(surface.point(0.0, 0.0), float).reshape(3) + robot.base_pose[:3, 3])
    centre[2] = max(centre[2], 0.35)
    scene.set_camera(centre + np.array([0.48, -0.8, 0.4]), centre)
    return scene
