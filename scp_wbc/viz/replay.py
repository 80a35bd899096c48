"""Record a run and export it as a self-contained Meshcat HTML replay.

A :class:`ReplayRecorder` keeps frames at a fixed rate (robot configuration, stain mask,
overlays). :meth:`ReplayRecorder.animation` turns them into a ``meshcat.animation.Animation``:
robot links, tool and tool triad move; stain tiles vanish when their cells are wiped; every
distinct set of intents / mapped points / DMP path becomes its own object shown only while it
was current; the force rod follows the estimated force.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scp_wbc.viz.scene import ROOT, MeshcatScene, force_transform, point_cloud, rgb_hex, rod_matrix


@dataclass
class ReplayFrame:
    """One recorded instant: time s, q rad, optional stain mask and overlays (world, m / N)."""

    t: float
    q: np.ndarray
    dirty: np.ndarray | None = None
    force_origin: np.ndarray | None = None
    force: np.ndarray | None = None
    overlays: dict[str, int] = field(default_factory=dict)  # overlay kind -> version index (-1 none)


class ReplayRecorder:
    """Collects frames of a run at ``fps`` (frames closer than 1/fps to the last kept are dropped).

    Overlays (``intents``, ``mapped``, ``path``) are stored once per change: pass them only when
    they change (e.g. once per policy step), ``None`` keeps the previous one, an empty array
    clears it.
    """

    KINDS = ("intents", "mapped", "path")

    def __init__(self, scene: MeshcatScene, fps: float = 30.0):
        if fps <= 0:
            raise ValueError(f"replay fps must be > 0, got {fps}")
        self.scene = scene
        self.fps = float(fps)
        self.frames: list[ReplayFrame] = []
        self.versions: dict[str, list[np.ndarray]] = {k: [] for k in self.KINDS}
        self._current = {k: -1 for k in self.KINDS}

    def record(self, t: float, q: np.ndarray, *, dirty: np.ndarray | None = None,
               intents: np.ndarray | None = None, mapped: np.ndarray | None = None,
               path: np.ndarray | None = None, force_origin: np.ndarray | None = None,
               force: np.ndarray | None = None) -> bool:
        """Add a frame at time ``t`` (s); returns False when dropped by the frame-rate decimation
        (overlay changes are kept either way)."""
        for kind, pts in (("intents", intents), ("mapped", mapped), ("path", path)):
            if pts is None:
                continue
            pts = np.asarray(pts, float).reshape(-1, 3)
            if len(pts) == 0:
                self._current[kind] = -1
            else:
                self.versions[kind].append(pts.copy())
                self._current[kind] = len(self.versions[kind]) - 1
        if self.frames and t - self.frames[-1].t < 1.0 / self.fps - 1e-9:
            return False
        self.frames.append(ReplayFrame(
            t=float(t), q=np.asarray(q, float).copy(),
            dirty=None if dirty is None else np.asarray(dirty, bool).copy(),
            force_origin=None if force_origin is None else np.asarray(force_origin, float).copy(),
            force=None if force is None else np.asarray(force, float).copy(),
            overlays=dict(self._current)))
        return True

    def __len__(self) -> int:
        return len(self.frames)

    def _overlay_objects(self) -> dict[str, list[str]]:
        """Create one hidden object per overlay version; returns kind -> node paths."""
        import meshcat.geometry as g

        st = self.scene.style
        colors = {"intents": st.intents, "mapped": st.mapped, "path": st.path}
        out: dict[str, list[str]] = {}
        for kind in self.KINDS:
            base = self.scene.root["replay"][kind]
            base.delete()
            paths = []
            for i, pts in enumerate(self.versions[kind]):
                node = base[f"v{i}"]
                if kind == "path":
                    if len(pts) < 2:
                        pts = np.vstack([pts, pts])
                    node.set_object(g.Line(g.PointsGeometry(pts.T), g.LineBasicMaterial(color=rgb_hex(colors[kind]))))
                else:
                    node.set_object(point_cloud(pts, colors[kind], st.point_size))
                node.set_property("visible", False)
                paths.append(f"{ROOT}/replay/{kind}/v{i}")
            out[kind] = paths
        # the live overlays would otherwise sit on top of the replay
        for kind in self.KINDS:
            self.scene.root[kind].set_property("visible", False)
        return out

    def animation(self):
        """Build the ``meshcat.animation.Animation`` of the recorded frames (frame k at t_k)."""
        from meshcat.animation import Animation

        if not self.frames:
            raise ValueError("nothing recorded: call record() at least once")
        scene = self.scene
        anim = Animation(default_framerate=self.fps)
        t0 = self.frames[0].t
        overlay_paths = self._overlay_objects()
        tiles = scene.stains
        prev_vis = None
        prev_overlay = {k: None for k in self.KINDS}
        last = len(self.frames) - 1
        for idx, fr in enumerate(self.frames):
            k = int(round((fr.t - t0) * self.fps))
            with anim.at_frame(scene.vis, k) as frame:
                for path, T in scene.geometry_transforms(fr.q).items():
                    frame[path].set_transform(T)
                if tiles is not None and fr.dirty is not None:
                    vis = tiles.visibility(fr.dirty)
                    for j in range(len(vis)):
                        if prev_vis is None or vis[j] != prev_vis[j] or idx == last:
                            frame[f"{ROOT}/stains/{tiles.name(j)}"].set_property("visible", "boolean", bool(vis[j]))
                    prev_vis = vis
                for kind in self.KINDS:
                    cur = fr.overlays.get(kind, -1)
                    if cur != prev_overlay[kind] or idx == 0:
                        for i, p in enumerate(overlay_paths[kind]):
                            if idx == 0 or i in (cur, prev_overlay[kind]):
                                frame[p].set_property("visible", "boolean", i == cur)
                        prev_overlay[kind] = cur
                if fr.force is not None:
                    origin = fr.force_origin if fr.force_origin is not None else scene.robot.frame_pose(fr.q)[:3, 3]
                    T, length = force_transform(origin, fr.force, scene.style.force_scale)
                    frame[f"{ROOT}/force"].set_transform(T)
                    frame[f"{ROOT}/force/rod"].set_transform(rod_matrix(length))
                    frame[f"{ROOT}/force/rod"].set_property("scale", "vector3", [1.0, length, 1.0])
        if any(fr.force is not None for fr in self.frames):
            first = next(fr for fr in self.frames if fr.force is not None)
            scene.set_force(first.force_origin if first.force_origin is not None else np.zeros(3), first.force)
        return anim

    def export_html(self, path: str | Path, play: bool = True, repetitions: int = 1) -> Path:
        """Set the animation on the scene and write ``scene.static_html()`` to ``path``."""
        anim = self.animation()
        first = self.frames[0]
        self.scene.show_robot(first.q)  # the page shows frame 0 until the animation runs
        if first.dirty is not None:
            self.scene.update_stains(first.dirty)
        self.scene.vis.set_animation(anim, play=play, repetitions=repetitions)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.scene.static_html(), encoding="utf-8")
        return path


def replay_log(scene: MeshcatScene, times: np.ndarray, q: np.ndarray, path: str | Path, *,
               dirty: np.ndarray | None = None, force: np.ndarray | None = None,
               force_origin: np.ndarray | None = None, fps: float = 30.0, extra: dict[str, Any] | None = None) -> Path:
    """Replay a logged run (``times`` (T,) s, ``q`` (T, n) rad, optional ``dirty`` (T, nx, ny),
    ``force`` (T, 3) N, ``force_origin`` (T, 3) m) into an HTML file at ``path``."""
    times = np.asarray(times, float)
    q = np.asarray(q, float)
    if q.ndim != 2 or len(q) != len(times):
        raise ValueError(f"replay_log: q must be (T, n) with T = len(times) = {len(times)}, got {q.shape}")
    rec = ReplayRecorder(scene, fps)
    for i, t in enumerate(times):
        kw: dict[str, Any] = {}
        if dirty is not None:
            kw["dirty"] = dirty[i]
        if force is not None:
            kw["force"] = force[i]
            kw["force_origin"] = None if force_origin is None else force_origin[i]
        if extra:
            for key, seq in extra.items():
                if i in seq:
                    kw[key] = seq[i]
        rec.record(float(t), q[i], **kw)
    return rec.export_html(path)


def stain_removal_times(stains: Any, surface: Any, times: np.ndarray, tool_pos: np.ndarray,
                        stroke_id: np.ndarray) -> np.ndarray:
    """(nx, ny) time (s) at which each cell was wiped, inf for cells never wiped.

    Uses ``stains.removed_by`` (the stroke that removed each cell): the cell disappears at the
    sample of that stroke where the tool passed closest to it (surface-local distance)."""
    from scipy.spatial import cKDTree

    removed_by = np.asarray(stains.removed_by)
    out = np.full(removed_by.shape, np.inf)
    local = np.asarray(surface.to_local(np.asarray(tool_pos, float)), float)[..., :2]
    stroke_id = np.asarray(stroke_id)
    for s in np.unique(removed_by[removed_by >= 0]):
        samples = np.nonzero(stroke_id == s)[0]
        ii, jj = np.nonzero(removed_by == s)
        if len(samples) == 0:
            out[ii, jj] = times[0]
            continue
        _, nearest = cKDTree(local[samples]).query(np.stack([stains.xs[ii], stains.ys[jj]], axis=1))
        out[ii, jj] = np.asarray(times)[samples[nearest]]
    return out


def replay_run_log(scene: MeshcatScene, log: Any, path: str | Path, *, stains: Any = None,
                   fps: float = 30.0) -> Path:
    """Write the HTML replay of a :class:`scp_wbc.eval.log.RunLog` (robot motion, estimated normal
    force along the tool's approach axis, and, with the episode's final ``StainField``, the stains
    disappearing as they were wiped). ``scene`` must show the log's robot and task surface."""
    from scp_wbc.quaternion import quat_to_matrix

    times = np.asarray(log.time, float)
    removal = None
    if stains is not None:
        if scene.stains is None:
            scene.set_stains(stains)
        removal = stain_removal_times(stains, scene.surface, times, log.tool_pos, log.stroke_id)
    rec = ReplayRecorder(scene, fps)
    z = quat_to_matrix(np.asarray(log.tool_quat, float))[..., :, 2]
    for i, t in enumerate(times):
        if rec.frames and t - rec.frames[-1].t < 1.0 / rec.fps - 1e-9 and i != len(times) - 1:
            continue
        dirty = None if removal is None else (np.asarray(stains.initial, bool) & (removal > t))
        rec.record(float(t), log.q[i], dirty=dirty, force_origin=log.tool_pos[i],
                   force=-float(log.force_est[i]) * z[i])
    return rec.export_html(path)
