"""Decimated live Meshcat updates that never hold up a 1 kHz control loop.

``LiveView.tick`` is called every control tick; it does nothing except on every ``every``-th
tick, and then only hands the latest state to a background sender thread (a one-slot
mailbox: a newer state replaces one that has not been sent yet, so a slow viewer drops frames
instead of delaying the loop). With ``threaded=False`` the update is sent in the caller's
thread, and after an update that took longer than its share of the tick budget the following
due ticks are skipped until that time has been paid back.

The meshcat connection is not thread-safe: while a threaded ``LiveView`` is open, send scene
updates only through it (or call :meth:`LiveView.flush` first).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from scp_wbc.viz.scene import MeshcatScene


@dataclass
class LiveStats:
    """Counters: ``due`` ticks that asked for an update, ``sent`` updates drawn, ``dropped`` ones
    replaced or skipped, ``last_update_s`` duration of the last draw (s)."""

    due: int = 0
    sent: int = 0
    dropped: int = 0
    last_update_s: float = 0.0


class LiveView:
    """Live view of a run in a :class:`MeshcatScene`.

    Args:
        scene: the scene to update.
        every: draw every ``every``-th tick (e.g. 50 at 1 kHz = 20 Hz).
        threaded: send from a background thread (default) or inline with skipping.
        dt: control period (s), for the inline mode's time budget.
    """

    def __init__(self, scene: MeshcatScene, every: int = 50, threaded: bool = True, dt: float = 1e-3):
        if every < 1:
            raise ValueError(f"live view: 'every' must be >= 1 tick, got {every}")
        self.scene = scene
        self.every = int(every)
        self.threaded = bool(threaded)
        self.dt = float(dt)
        self.stats = LiveStats()
        self._count = 0
        self._skip_until = 0
        self._pending: dict[str, Any] | None = None
        self._cond = threading.Condition()
        self._stop = False
        self._busy = False
        self._thread: threading.Thread | None = None
        if self.threaded:
            self._thread = threading.Thread(target=self._run, name="meshcat-live", daemon=True)
            self._thread.start()

    def tick(self, q: np.ndarray, *, dirty: np.ndarray | None = None, intents: np.ndarray | None = None,
             mapped: np.ndarray | None = None, path: np.ndarray | None = None,
             force_origin: np.ndarray | None = None, force: np.ndarray | None = None) -> bool:
        """Offer the current state; returns True when it was queued (threaded) or drawn (inline).
        Arrays are copied only on due ticks."""
        self._count += 1
        if self._count % self.every:
            return False
        self.stats.due += 1
        state = {"q": np.array(q, float)}
        for key, val in (("dirty", dirty), ("intents", intents), ("mapped", mapped), ("path", path),
                         ("force_origin", force_origin), ("force", force)):
            if val is not None:
                state[key] = np.array(val)
        if self.threaded:
            with self._cond:
                if self._pending is not None:
                    self.stats.dropped += 1
                    # keep overlays that were not drawn yet unless the new state brings its own
                    for key, val in self._pending.items():
                        state.setdefault(key, val)
                self._pending = state
                self._cond.notify()
            return True
        if self._count < self._skip_until:
            self.stats.dropped += 1
            return False
        t0 = time.perf_counter()
        self._draw(state)
        took = time.perf_counter() - t0
        budget = self.every * self.dt
        if took > budget:  # pay the time back by skipping as many due ticks as it overran
            self._skip_until = self._count + int(np.ceil(took / self.dt))
        return True

    def _draw(self, state: dict[str, Any]) -> None:
        t0 = time.perf_counter()
        scene = self.scene
        scene.show_robot(state["q"])
        if "dirty" in state:
            scene.update_stains(state["dirty"])
        if "intents" in state:
            scene.set_intents(state["intents"])
        if "mapped" in state:
            scene.set_mapped(state["mapped"])
        if "path" in state:
            scene.set_path(state["path"])
        if "force" in state:
            origin = state.get("force_origin")
            if origin is None:
                origin = scene.robot.frame_pose(state["q"])[:3, 3]
            scene.set_force(origin, state["force"])
        self.stats.sent += 1
        self.stats.last_update_s = time.perf_counter() - t0

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._stop:
                    self._cond.wait()
                if self._stop and self._pending is None:
                    return
                state, self._pending = self._pending, None
                self._busy = True
            try:
                self._draw(state)
            except Exception:  # a closed viewer must not take the control loop down
                self.stats.dropped += 1
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()

    def flush(self, timeout: float = 5.0) -> None:
        """Wait until the queued state has been drawn (threaded mode)."""
        if not self.threaded:
            return
        end = time.monotonic() + timeout
        with self._cond:
            while (self._pending is not None or self._busy) and time.monotonic() < end:
                self._cond.wait(timeout=max(0.0, end - time.monotonic()))

    def close(self) -> None:
        """Draw what is queued and stop the sender thread."""
        if self._thread is None:
            return
        self.flush()
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self._thread.join(timeout=5.0)
        self._thread = None

    def __enter__(self) -> "LiveView":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
