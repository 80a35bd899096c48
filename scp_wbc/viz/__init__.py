"""Meshcat views of a run: the scene, decimated live updates, self-contained HTML replays."""

from scp_wbc.viz.live import LiveView
from scp_wbc.viz.replay import ReplayRecorder, replay_log, replay_run_log
from scp_wbc.viz.scene import MeshcatScene, SceneStyle, scene_for_task

__all__ = ["MeshcatScene", "SceneStyle", "scene_for_task", "LiveView", "ReplayRecorder", "replay_log",
           "replay_run_log"]
