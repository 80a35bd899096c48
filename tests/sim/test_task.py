"""Task files load strictly and place reachable surfaces."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from scp_wbc.config import ConfigError, to_dict
from scp_wbc.paths import tasks_dir
from scp_wbc.sim.task import load_task, task_from_dict
from scp_wbc.sim.tools import tool_inertia, tool_offset

TASKS = ["whiteboard", "freeform", "windscreen"]


@pytest.mark.parametrize("name", TASKS)
def test_shipped_tasks_load_with_typed_sections(name):
    task = load_task(name)
    assert task.name == name
    assert type(task.controller).__name__ == "ControllerConfig"
    assert type(task.stains).__name__ == "StainSpec"
    surf = task.make_surface()
    c = surf.point(0.0, 0.0)
    assert 0.45 < c[0] < 0.8 and abs(c[1]) < 0.1  # in front of the robot
    assert surf.normal(0.0, 0.0)[2] > 0.5  # facing up / towards the robot


@pytest.mark.parametrize("robot_name,name", [("iiwa14", "whiteboard"), ("iiwa14", "freeform"),
                                             ("iiwa14", "windscreen"), ("panda", "whiteboard")])
def test_task_region_is_reachable(robot_name, name):
    from scp_wbc.robot import load_robot
    from scp_wbc.robot.ik import solve_pose_ik, surface_tool_pose, task_tilt_deg
    from scp_wbc.sim.tools import mount_tool

    robot = load_robot(robot_name)
    task = load_task(name)
    mount_tool(robot, task.tool)
    surf = task.make_surface(robot.base_pose)
    a, b = surf.size
    misses = []
    for x in np.linspace(-a / 2 + 0.05, a / 2 - 0.05, 3):
        for y in np.linspace(-b / 2 + 0.05, b / 2 - 0.05, 3):
            res = solve_pose_ik(robot, surface_tool_pose(surf, x, y, 0.0, task_tilt_deg(task)), robot.q_home,
                                restarts=5)
            if not res.success:
                misses.append((round(x, 3), round(y, 3)))
    assert not misses


def test_round_trip_through_to_dict(tmp_path):
    task = load_task("windscreen")
    data = to_dict(task)
    path = tmp_path / "copy.yaml"
    path.write_text(yaml.safe_dump(data))
    again = load_task(path)
    assert again.surface == task.surface and again.tool == task.tool and again.contact == task.contact


def _base() -> dict:
    return yaml.safe_load((tasks_dir() / "whiteboard.yaml").read_text())


def test_unknown_key_names_file_and_key(tmp_path):
    data = _base()
    data["tool"]["sponge"]["softness"] = 3
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"bad.yaml.*tool.sponge.softness.*unknown key"):
        load_task(p)
    data = _base()
    data["episod"] = {}
    with pytest.raises(ConfigError, match=r"x.yaml.*'episod'"):
        task_from_dict(data, "x.yaml")
    data = _base()
    data["scp"]["free_distanc"] = [0.01, 0.02]
    with pytest.raises(ConfigError, match=r"x.yaml.*scp.free_distanc.*unknown key"):
        task_from_dict(data, "x.yaml")


@pytest.mark.parametrize("path,value,pattern", [
    (("contact", "force_ref"), 100.0, r"contact.force_ref.*out of range"),
    (("tool", "type"), "mop", r"tool.type.*expected one of"),
    (("tool", "sponge", "thickness"), "thick", r"tool.sponge.thickness.*number"),
    (("cameras", "names"), ["top"], r"cameras.names"),
    (("cameras", "framing"), 0.1, r"cameras.framing.*out of range"),
    (("episode", "policy_hz"), 0.0, r"episode.policy_hz.*out of range"),
    (("controller", "force", "kq"), 1.0, r"controller.force.kq"),
    (("stains", "colour"), [1, 0, 0], r"stains.colour"),
])
def test_bad_values_name_the_key(path, value, pattern):
    data = _base()
    d = data
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value
    with pytest.raises(ConfigError, match=pattern):
        task_from_dict(data, "task.yaml")


def test_mesh_task_missing_file_and_relative_path(tmp_path):
    from scp_wbc.sim.surfaces import surface_from_dict, write_obj

    data = _base()
    data["surface"] = {"type": "mesh", "path": "cad/board.obj", "pose": {"xyz": [0.5, 0, 0.15]}}
    p = tmp_path / "mine.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"mine.yaml.*surface.path.*not found.*board.obj"):
        load_task(p)
    (tmp_path / "cad").mkdir()
    V, F = surface_from_dict({"type": "bumps", "size": [0.3, 0.3]}).mesh(0.01)
    write_obj(tmp_path / "cad" / "board.obj", V, F)
    task = load_task(p)
    surf = task.make_surface()
    assert surf.size == pytest.approx((0.3, 0.3))
    assert surf.point(0, 0)[2] > 0.15


def test_tool_offset_and_inertia():
    sponge = load_task("whiteboard").tool
    T = tool_offset(sponge)
    assert T[2, 3] == pytest.approx(sponge.handle_length + sponge.sponge.thickness)
    np.testing.assert_allclose(T[:3, :3], np.eye(3))
    inertia = tool_inertia(sponge)
    assert inertia.mass == pytest.approx(sponge.mass + sponge.sponge.pad_mass)
    assert 0 < inertia.com[2] < T[2, 3] and np.all(inertia.inertia_diag > 0)
    sq = load_task("windscreen").tool
    inertia = tool_inertia(sq)
    assert inertia.mass == pytest.approx(sq.mass + sq.squeegee.segments * sq.squeegee.segment_mass)
    assert inertia.inertia_diag[1] > inertia.inertia_diag[2] * 0.5  # long blade along x
