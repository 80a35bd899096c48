"""scp-wbc: whole-body control with a surface-constrained learned planner."""

import os as _os

__version__ = "0.1.0"

# Offscreen rendering without a display: MuJoCo reads MUJOCO_GL when it is first imported.
if not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")
