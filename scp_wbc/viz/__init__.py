"""Meshcat views of a run: live scene, decimated live updates, HTML replays."""

from scp_wbc.viz.scene import MeshcatScene, SceneStyle, scene_for_task

__all__ = ["MeshcatScene", "SceneStyle", "scene_for_task"]
