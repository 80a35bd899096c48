"""scp-wbc: whole-body control with a surface-constrained learned planner."""

import os as _os

__version__ = "0.1.0"

# Offscreen rendering without a display: MuJoCo reads MUJOCO_GL when it is first imported.
if not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")

# Portable numerics (SCP_WBC_NUMERICS=portable) must be in place before numpy, torch or ProxSuite load.
from scp_wbc import numerics as _numerics  # noqa: E402

_numerics.apply()
