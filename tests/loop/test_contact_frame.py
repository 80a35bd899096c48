"""Where the controller's contact frame is taken (under the reference, or the commanded one nearest
the tool), controller options of a closed loop, and how evaluations written before either replay."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pytest

from scp_wbc.eval.runner import CONTACT_FRAMES, ContactFrameTracker, LoopConfig, RunnerError


def test_tracker_returns_the_stored_frame_nearest_the_tool():
    tr = ContactFrameTracker(capacity=100, stride=1)
    up = np.array([0.0, 0.0, 1.0])
    tilted = np.array([0.6, 0.0, 0.8])
    for i in range(50):  # a path along x, tilting halfway
        p, n = tr.update(np.array([0.01 * i, 0.0, 0.0]), up if i < 25 else tilted, np.array([0.102, 0.0, 0.01]))
    np.testing.assert_allclose(p, [0.10, 0.0, 0.0])
    np.testing.assert_allclose(n, up)
    # a tool on the tilted half gets that half's normal
    p, n = tr.update(np.array([0.5, 0.0, 0.0]), tilted, np.array([0.31, 0.0, 0.0]))
    np.testing.assert_allclose(p, [0.31, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(n, tilted)
    p[0] = 99.0  # a copy: the buffer is untouched
    assert tr.update(np.zeros(3), up, np.array([0.31, 0.0, 0.0]))[0][0] == pytest.approx(0.31)


def test_tracker_forgets_frames_older_than_its_capacity():
    tr = ContactFrameTracker(capacity=10, stride=1)
    n = np.array([0.0, 0.0, 1.0])
    for i in range(30):
        p, _ = tr.update(np.array([float(i), 0.0, 0.0]), n, np.zeros(3))
    assert p[0] == 20.0  # the nearest of the last ten (20 .. 29)
    tr.reset()
    p, _ = tr.update(np.array([5.0, 0.0, 0.0]), n, np.zeros(3))
    assert p[0] == 5.0


def test_tracker_stores_every_stride_th_frame_and_weighs_this_ticks_own():
    tr = ContactFrameTracker(capacity=100, stride=10)
    n = np.array([0.0, 0.0, 1.0])
    for i in range(35):  # stored: 0, 10, 20, 30
        p, _ = tr.update(np.array([float(i), 0.0, 0.0]), n, np.array([13.0, 0.0, 0.0]))
    assert p[0] == 10.0
    p, _ = tr.update(np.array([12.5, 0.0, 0.0]), n, np.array([13.0, 0.0, 0.0]))
    assert p[0] == 12.5  # this tick's frame, nearer than any stored


def test_loop_config_checks_the_contact_frame():
    LoopConfig(contact_frame="reference").validate()
    with pytest.raises(RunnerError, match="contact_frame"):
        LoopConfig(contact_frame="flange").validate()
    with pytest.raises(RunnerError, match="contact_lookback"):
        LoopConfig(contact_lookback=-1.0).validate()


def test_cli_spells_the_runner_choices():
    from scp_wbc.eval import loop_commands

    assert tuple(loop_commands.CONTACT_FRAMES) == tuple(CONTACT_FRAMES)


def _running_ahead_method():
    """Holds the tool still while its commanded contact point runs away along +x at 0.2 m/s."""
    from scp_wbc.methods.base import Method

    class RunningAhead(Method):
        name = "running_ahead"
        uses_policy = False

        def plan(self, intents, robot_state, t):
            raise NotImplementedError

        def reset(self, obs0, robot_state, t=0.0):
            super().reset(obs0, robot_state, t)
            self.p0 = robot_state.tool_pose[:3, 3].copy()
            self.sent = []

        def reference(self, t):
            cmd = super().reference(t)
            cmd.contact_point = self.p0 + np.array([0.2 * t, 0.0, -0.05])
            cmd.contact_normal = np.array([np.sin(t), 0.0, np.cos(t)])  # tilts as it runs
            self.sent.append(cmd.contact_point.copy())
            return cmd

    return RunningAhead()


@pytest.mark.parametrize("where", ["tool", "reference"])
def test_closed_loop_gives_the_controller_the_frame_under_the_tool(where):
    from scp_wbc.eval.runner import ClosedLoop
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.stains import StainField
    from scp_wbc.sim.task import load_task

    task = load_task("whiteboard")
    robot = load_robot("iiwa14")
    method = _running_ahead_method()
    loop = ClosedLoop(task, robot, method, loop=LoopConfig(time_budget=0.6, contact_frame=where))
    seen = []
    update = None

    def spy(q, dq, tau, ref, contact=None):
        seen.append((contact.point.copy(), contact.normal.copy(), loop.plant.tool_pose()[:3, 3].copy()))
        return update(q, dq, tau, ref, contact)

    orig_build = loop._build

    def build(seed):
        nonlocal update
        orig_build(seed)
        update = loop.controller.update
        loop.controller.update = spy

    loop._build = build
    stains = StainField.from_spec(task.stains, task.surface.size, np.random.default_rng(0))
    res = loop.run(stains, seed=0)
    assert res.sim_time == pytest.approx(0.6)
    point, normal, tool = seen[-1]
    sent = method.sent[-1]
    if where == "reference":  # what the method sent, 12 cm ahead of the tool by now
        np.testing.assert_allclose(point, sent)
        assert np.linalg.norm(point - tool) > 0.1
    else:  # the frame sent when the point passed the tool: the first one, 5 cm under it
        np.testing.assert_allclose(point, method.sent[0])
        np.testing.assert_allclose(normal, [0.0, 0.0, 1.0])
        assert np.linalg.norm(point - tool) < 0.06
        assert np.linalg.norm(sent - tool) > 0.1


def test_an_evaluation_written_before_the_contact_frame_replays_under_the_reference(tmp_path):
    from scp_wbc.eval.loop_eval import EvalSpec, evaluate, load_spec

    spec = {"task": "whiteboard", "robot": "iiwa14", "method": "expert", "groups": 1, "trials": 1, "seed": 0,
            "checkpoint": None, "demos": None, "ee_frame": None, "time_budget": 0.2, "latency": "measured",
            "workers": 1, "keep_logs_per_group": 0, "save_all_logs": False, "disturbances": {},
            "method_options": []}
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    old = load_spec(tmp_path)
    assert old.contact_frame == "reference"
    assert old.controller_options == ["normal_alignment.follow_reference=false"]
    new = EvalSpec(task="whiteboard", robot="iiwa14", method="expert")
    assert new.contact_frame == "tool" and new.controller_options == []
    # resuming it under the new default would mix two contact frames in one evaluation
    with pytest.raises(ValueError, match="contact frame reference"):
        evaluate(EvalSpec(task="whiteboard", robot="iiwa14", method="expert", groups=1, trials=1, time_budget=0.2),
                 tmp_path, progress=False)


def test_controller_options_reach_the_controller_and_bad_ones_fail_first(tmp_path):
    from scp_wbc.config import ConfigError
    from scp_wbc.eval.loop_eval import EvalSpec, evaluate
    from scp_wbc.eval.runner import ClosedLoop
    from scp_wbc.methods import make_method
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.task import load_task

    loop = ClosedLoop(load_task("whiteboard"), load_robot("iiwa14"), make_method("expert"),
                      loop=LoopConfig(controller_options=["normal_alignment.kp=123", "force.force_ref=7"]))
    loop._build(0)
    c = loop.controller.config
    assert c.normal_alignment.kp == 123.0 and c.force.force_ref == 7.0 and c.normal_alignment.follow_reference
    assert loop.controller.alignment_task.kp == 123.0
    loop.plant.close()
    with pytest.raises(ConfigError, match="normal_alignment.kpp"):
        evaluate(EvalSpec(task="whiteboard", robot="iiwa14", method="expert", controller_options=["normal_alignment.kpp=1"]),
                 tmp_path / "ev", progress=False)
    assert not (tmp_path / "ev").exists()
