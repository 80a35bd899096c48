"""MuJoCo world: task surfaces, tools, scene building, the torque-controlled plant, cameras.

Offscreen rendering needs an OpenGL platform chosen before ``mujoco`` is imported; without a
display, ``MUJOCO_GL`` defaults to ``egl`` here (set it yourself to override, e.g. ``osmesa``).
"""

import os as _os

if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"
