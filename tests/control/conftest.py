import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pytest

from scp_wbc.robot import load_robot

ROBOTS = ("iiwa14", "panda")


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    r = load_robot(request.param)
    r.set_tool(_tool_offset(), mass=0.3, com=(0.0, 0.0, 0.03), inertia_diag=(1e-4, 1e-4, 1e-4))
    return r


def _tool_offset() -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = 0.08
    return T
