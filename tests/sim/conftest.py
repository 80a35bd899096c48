"""Fixtures for the plant tests."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest


@pytest.fixture(scope="module")
def iiwa():
    from scp_wbc.robot import load_robot

    return load_robot("iiwa14")
