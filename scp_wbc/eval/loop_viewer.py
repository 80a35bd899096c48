"""Meshcat view of a closed-loop episode: live (decimated, threaded) and/or recorded for replay.

Drawn: robot, surface, stains disappearing as they are wiped, the policy's intents (orange),
their mapped surface points (purple), the segment's reference path, and the estimated normal
force along the tool's approach axis. The live view sends from a background thread and drops
frames rather than slowing the 1 kHz loop; the recorder keeps ``fps`` frames per second for
the self-contained HTML replay.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


class LoopViewer:
    """Runner viewer (``every``, ``start``, ``update``, ``finish``) on :mod:`scp_wbc.viz`.

    Args:
        live: open a live Meshcat view (prints its URL through ``on_url``).
        replay: path of the HTML replay to write at the end (None: no replay).
        fps: frames per second, live and recorded (sets ``every`` at 1 kHz).
        zmq_url: an existing meshcat-server to draw into (default: start one).
    """

    def __init__(self, *, live: bool = False, replay: str | Path | None = None, fps: float = 30.0,
                 zmq_url: str | None = None, on_url: Any = None, dt: float = 1e-3) -> None:
        self.live = live
        self.replay = Path(replay) if replay is not None else None
        self.fps = float(fps)
        self.every = max(1, int(round(1.0 / (self.fps * dt))))
        self.zmq_url = zmq_url
        self.on_url = on_url
        self.scene: Any = None
        self.view: Any = None
        self.recorder: Any = None
        self._seg_id: int | None = None
        self.written: Path | None = None

    def start(self, loop: Any, stains: Any) -> None:
        from scp_wbc.viz import LiveView, ReplayRecorder, scene_for_task

        self.scene = scene_for_task(loop.robot, loop.world_task, q=loop.plant.q, stains=stains, zmq_url=self.zmq_url)
        if self.live:
            self.view = LiveView(self.scene, every=1, threaded=True)
            if self.on_url is not None:
                self.on_url(self.scene.url)
        if self.replay is not None:
            self.recorder = ReplayRecorder(self.scene, fps=self.fps)
        self._seg_id = None

    def _overlays(self, loop: Any, t: float) -> dict[str, np.ndarray]:
        seg = loop.method.active_segment(t) if hasattr(loop.method, "active_segment") else None
        if seg is None or id(seg) == self._seg_id:
            return {}
        self._seg_id = id(seg)
        out: dict[str, np.ndarray] = {"path": seg.positions[::20]}
        if seg.intents is not None:
            out["intents"] = seg.intents.positions
        out["mapped"] = seg.mapped_positions if seg.mapped_positions is not None else np.zeros((0, 3))
        return out

    def update(self, loop: Any, stains: Any, t: float) -> None:
        q = loop.plant.q
        T = loop.plant.tool_pose()
        f = -float(getattr(loop, "_force_est", 0.0)) * T[:3, 2]
        ov = self._overlays(loop, t)
        kw = dict(dirty=stains.dirty, force_origin=T[:3, 3], force=f, **ov)
        if self.view is not None:
            self.view.tick(q, **kw)
        if self.recorder is not None:
            self.recorder.record(t, q, **kw)

    def finish(self, loop: Any, stains: Any, t: float) -> None:
        q = loop.plant.q
        if self.recorder is not None:
            self.recorder.record(t + 1.0 / self.fps, q, dirty=stains.dirty)
            self.replay.parent.mkdir(parents=True, exist_ok=True)
            self.written = self.recorder.export_html(self.replay)
        if self.view is not None:
            self.view.flush()
            self.view.close()

    def close(self) -> None:
        if self.scene is not None:
            self.scene.close()
            self.scene = None
