"""``scp-wbc run``, ``eval`` (closed loop, resumable), ``report`` and the robustness options."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pytest

from scp_wbc.cli import main

FIELDS = ("task", "robot", "method", "success_mean", "success_std", "awt", "sae_pos_mm", "sae_ori_deg",
          "peak_acc", "peak_acc_median", "unsafe_events", "trials", "seed", "config", "version")


def test_run_without_checkpoint_names_the_commands(tmp_path, capsys):
    rc = main(["run", "--task", "freeform", "--method", "dp", "--checkpoint", str(tmp_path / "none.pt"),
               "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1
    assert "scp-wbc demos --task freeform" in err[0] and "scp-wbc train" in err[0]


def test_run_bad_argument_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "--method", "nope"])
    assert exc.value.code == 2


def test_run_expert_writes_record_log_and_replay(tmp_path, capsys):
    from scp_wbc.eval.log import RunLog

    out = tmp_path / "run"
    rc = main(["run", "--method", "expert", "--time-budget", "1.5", "--out", str(out)])
    assert rc == 0
    recs = json.loads((out / "results.json").read_text())
    assert len(recs) == 1 and all(k in recs[0] for k in FIELDS)
    assert recs[0]["method"] == "expert" and recs[0]["trials"] == 1
    numerics = recs[0]["config"]["numerics"]  # the CPU code paths it ran on
    assert numerics["mode"] == "native" and numerics["proxsuite_build"].startswith("proxsuite_pywrap")
    log = RunLog.load(out / "log.npz")
    assert log.time[-1] == pytest.approx(1.5, abs=0.02)
    assert log.ref_pos.shape == (len(log.time), 3)  # the reference the controller was sent
    assert np.all(np.linalg.norm(log.ref_pos - log.tool_pos, axis=1) < 0.05)
    assert log.ref_quat.shape == (len(log.time), 4)
    np.testing.assert_allclose(np.linalg.norm(log.ref_quat, axis=1), 1.0, atol=1e-9)
    html = (out / "replay.html").read_text()
    assert len(html) > 10_000 and "meshcat" in html.lower()
    assert str(out) in capsys.readouterr().out


def test_eval_closed_loop_resumes_and_reports(tmp_path):
    out = tmp_path / "ev"
    args = ["eval", "--task", "whiteboard", "--method", "expert", "--closed-loop", "--groups", "1", "--trials", "2",
            "--time-budget", "1.0", "--out", str(out), "--no-progress"]
    assert main(args) == 0
    lines = (out / "trials.jsonl").read_text().splitlines()
    assert len(lines) == 2
    rec = json.loads((out / "results.json").read_text())[0]
    assert all(k in rec for k in FIELDS) and rec["trials"] == 2
    peaks = [json.loads(line)["peak_acc"] for line in lines]
    assert rec["peak_acc"] == pytest.approx(np.mean(peaks)) and rec["peak_acc_median"] == pytest.approx(np.median(peaks))
    # a second call finds both trials done and runs nothing new
    assert main(args) == 0
    assert len((out / "trials.jsonl").read_text().splitlines()) == 2
    assert sorted(p.name for p in (out / "logs").iterdir()) == ["g0_t0.npz", "g0_t1.npz"]
    rep = tmp_path / "report"
    assert main(["report", "--results", str(tmp_path), "--out", str(rep)]) == 0
    md = (rep / "report.md").read_text()
    assert "### whiteboard" in md and "Succ" in md and "Expert" in md
    # both 1 s trials leave the board stained; their logs say where, and where the operator aimed
    aim = next(line for line in md.splitlines() if line.startswith("| closest aim / contact to a cell left"))
    gap = aim.split("|")[2].strip()
    assert gap.endswith("(2)") and float(gap.split()[0]) > 0 and gap.split()[1] == "/"
    part = next(line for line in md.splitlines() if line.startswith("| cells left that had some"))
    assert 0.0 <= float(part.split("|")[2]) <= 100.0
    unseen = next(line for line in md.splitlines() if line.startswith("| failed trials whose residue"))
    assert unseen.split("|")[2].strip() == "--"  # the operator renders no camera images
    for name in ("fig_sae_whiteboard.png", "fig_acc_whiteboard.png"):
        assert (rep / name).stat().st_size > 5_000


def test_run_from_eval_repeats_one_trial_of_an_evaluation(tmp_path, capsys):
    from scp_wbc.eval.log import RunLog

    # an evaluation run before in the same process leaves nothing behind (it once left its layouts)
    assert main(["eval", "--task", "whiteboard", "--method", "expert", "--closed-loop", "--groups", "1",
                 "--trials", "1", "--time-budget", "0.2", "--seed", "7", "--out", str(tmp_path / "other"),
                 "--no-progress"]) == 0
    ev = tmp_path / "ev"
    assert main(["eval", "--task", "whiteboard", "--method", "expert", "--closed-loop", "--groups", "2",
                 "--trials", "1", "--time-budget", "1.0", "--latency", "0.05", "--save-logs", "--out", str(ev),
                 "--no-progress"]) == 0
    capsys.readouterr()
    out = tmp_path / "again"
    assert main(["run", "--from-eval", str(ev), "--trial", "1", "0", "--no-replay", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "group 1 trial 0" in text and "same outcome as the evaluation's record" in text
    a, b = RunLog.load(out / "log.npz"), RunLog.load(ev / "logs" / "g1_t0.npz")
    np.testing.assert_array_equal(a.q, b.q)  # the same episode, tick for tick
    assert a.meta["layout"] == b.meta["layout"] != RunLog.load(ev / "logs" / "g0_t0.npz").meta["layout"]
    rec = json.loads((ev / "trials.jsonl").read_text().splitlines()[1])
    assert (rec["group"], rec["trial"]) == (1, 0)
    # resuming the evaluation with another latency would mix two settings in one table: refused
    assert main(["eval", "--task", "whiteboard", "--method", "expert", "--closed-loop", "--groups", "2",
                 "--trials", "2", "--time-budget", "1.0", "--out", str(ev), "--no-progress"]) == 2
    assert "latency 0.05" in capsys.readouterr().err
    assert len(a.meta["cells_left_xy"]) == rec["cells_left"] > 0
    assert np.all(np.abs(np.asarray(a.meta["cells_left_xy"])) < 0.25)  # surface-local, on the 0.32 x 0.50 m board

    # an evaluation record the re-run does not reproduce is reported as such
    lines = (ev / "trials.jsonl").read_text().splitlines()
    lines[1] = json.dumps({**rec, "cells_left": rec["cells_left"] + 1})
    (ev / "trials.jsonl").write_text("\n".join(lines) + "\n")
    assert main(["run", "--from-eval", str(ev), "--trial", "1", "0", "--no-replay", "--out", str(out)]) == 0
    assert "differs from the evaluation's record" in capsys.readouterr().out


@pytest.mark.parametrize("extra, msg", [
    (["--trial", "0", "0"], "go together"),
    (["--from-eval", "EV", "--trial", "0", "3"], "outside its 1 groups x 1 trials"),
    (["--from-eval", "EV", "--trial", "0", "0", "--task", "windscreen"], "--from-eval takes --task"),
    (["--from-eval", "NOWHERE", "--trial", "0", "0"], "no evaluation spec"),
    # a method option is added to the evaluation's (here: the expert, which takes none)
    (["--from-eval", "EV", "--trial", "0", "0", "--method-option", "lift_time=2.0"], "takes no options"),
])
def test_run_from_eval_bad_request_is_one_line_exit_2(extra, msg, tmp_path, capsys):
    ev = tmp_path / "ev"
    ev.mkdir()
    (ev / "spec.json").write_text(json.dumps({"task": "whiteboard", "robot": "iiwa14", "method": "expert",
                                              "groups": 1, "trials": 1}))
    extra = [{"EV": str(ev), "NOWHERE": str(tmp_path / "nowhere")}.get(x, x) for x in extra]
    assert main(["run", *extra, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and msg in err[0]


def test_report_without_results_is_an_error(tmp_path, capsys):
    assert main(["report", "--results", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert "no results.json" in capsys.readouterr().err


def test_displaced_surface_and_push_reach_the_plant():
    from scp_wbc.eval.runner import ClosedLoop, Disturbances, LoopConfig, displaced_task
    from scp_wbc.methods import make_method
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.stains import StainField
    from scp_wbc.sim.task import load_task

    task = load_task("whiteboard")
    moved = displaced_task(task, Disturbances(surface_offset=0.004, surface_tilt_deg=3.0))
    s0, s1 = task.make_surface(), moved.make_surface()
    p0 = np.asarray(s0.point(0.0, 0.0)).reshape(3)
    p1 = np.asarray(s1.point(0.0, 0.0)).reshape(3)
    np.testing.assert_allclose(p1 - p0, 0.004 * np.asarray(s0.normal(0.0, 0.0)).reshape(3), atol=1e-9)
    ang = np.degrees(np.arccos(np.clip(np.asarray(s0.normal(0, 0)).reshape(3) @ np.asarray(s1.normal(0, 0)).reshape(3), -1, 1)))
    assert ang == pytest.approx(3.0, abs=1e-6)
    assert task.surface.pose.xyz != moved.surface.pose.xyz  # the original is untouched

    robot = load_robot("iiwa14")
    dist = Disturbances(push_force=(0.0, 30.0, 0.0), push_delay=0.3, push_duration=0.2)
    cl = ClosedLoop(task, robot, make_method("expert"), loop=LoopConfig(time_budget=3.0), disturbances=dist)
    res = cl.run(StainField.from_spec(task.stains, task.surface.size, 0), seed=0)
    kinds = [e["event"] for e in res.log.events]
    assert "push_start" in kinds and "push_end" in kinds
    t_on = next(e["t"] for e in res.log.events if e["event"] == "push_start")
    t_off = next(e["t"] for e in res.log.events if e["event"] == "push_end")
    assert t_off - t_on == pytest.approx(0.2, abs=2e-3)


def test_a_moved_surface_does_not_move_the_start():
    from scp_wbc.eval.runner import ClosedLoop, Disturbances, LoopConfig, displaced_task, to_run_log
    from scp_wbc.expert.episode import start_configuration
    from scp_wbc.methods import make_method
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.stains import StainField
    from scp_wbc.sim.task import load_task

    task = load_task("whiteboard")
    robot = load_robot("iiwa14")

    def loop(**dist):
        return ClosedLoop(task, robot, make_method("expert"), loop=LoopConfig(time_budget=0.02),
                          disturbances=Disturbances(**dist))

    q_nom, ev = loop().start_configuration()
    assert ev is None
    q_moved, ev = loop(surface_offset=0.005, surface_tilt_deg=2.0).start_configuration()
    np.testing.assert_array_equal(q_moved, q_nom)
    assert ev is None
    # the approach IK above the tilted board alone lands on the arm's mirrored solution
    q_w = start_configuration(robot, displaced_task(task, Disturbances(surface_offset=0.005, surface_tilt_deg=2.0)))
    assert np.sign(q_w[0]) != np.sign(q_nom[0]) and abs(q_w[0] + q_nom[0]) < 0.1
    # a board raised 4 cm would leave the tool 1 cm above it: the start is above the moved board
    far = loop(surface_offset=0.04)
    q_far, ev = far.start_configuration()
    assert ev == "start:moved_approach"
    p = robot.frame_pose(q_far)[:3, 3]
    assert float(np.asarray(far.world_task.make_surface().project(p)[2])) == pytest.approx(0.05, abs=2e-3)
    res = far.run(StainField.from_spec(task.stains, task.surface.size, 0), seed=0)
    np.testing.assert_allclose(res.log.q[0], q_far, atol=1e-3)
    assert {"t": 0.0, "event": "start:moved_approach"} in to_run_log(res).meta["loop_events"]


def test_demo_runs_and_says_what_it_ran(tmp_path, capsys):
    rc = main(["demo", "--time-budget", "0.5", "--out", str(tmp_path / "demo")])
    out = capsys.readouterr().out
    assert rc == 0
    assert "demo: " in out and "windscreen" in out
    from scp_wbc.eval.episode import default_checkpoint

    if not default_checkpoint("windscreen", "iiwa14").is_file():
        assert "scripted operator" in out
    else:  # 0.5 s leave the glass stained: what the policy's cameras (wrist, side) showed of it
        line = next(x for x in out.splitlines() if x.startswith("the stain left, as the policy's cameras"))
        assert "wrist " in line and "side " in line and line.endswith(" px")
    assert (tmp_path / "demo" / "replay.html").is_file()
    assert "replay: " in out
    # the inference latency is fixed in simulated time, so the demo is the same episode anywhere
    assert "inference latency 0.05 s" in out
    assert json.loads((tmp_path / "demo" / "results.json").read_text())[0]["config"]["latency"] == 0.05


def test_scp_settings_come_from_the_task_file_and_method_options():
    from scp_wbc.config import ConfigError
    from scp_wbc.eval.episode import method_config
    from scp_wbc.sim.task import load_task

    sponge, squeegee = load_task("whiteboard"), load_task("windscreen")
    assert method_config("scp", [], sponge).free_distance == (0.03, 0.06)  # the task's scp: section
    assert method_config("scp", [], squeegee).free_distance == (0.008, 0.02)  # SCPConfig's default
    cfg = method_config("scp", ["free_distance=[0.01,0.05]", "primitive.max_speed=0.3"], sponge)
    assert cfg.free_distance == (0.01, 0.05) and cfg.primitive.max_speed == 0.3
    assert sponge.scp.free_distance == (0.03, 0.06)  # the task's own config is left as it was
    assert method_config("dp", [], sponge) is None
    assert (sponge.scp.lift_force, sponge.scp.lift_time, squeegee.scp.lift_time) == (2.0, 4.0, 4.0)
    for bad in ("lift_time=-1", "lift_force=-2", "lift_distance=[0.02,0.01]"):
        with pytest.raises(ConfigError, match=bad.split("=")[0]):
            method_config("scp", [bad], sponge)
    with pytest.raises(ConfigError, match="free_distanc"):
        method_config("scp", ["free_distanc=[0.01,0.05]"], sponge)
    with pytest.raises(ConfigError, match="takes no options"):
        method_config("dp", ["free_distance=[0.01,0.05]"], sponge)


def test_acp_execution_settings_come_from_method_options():
    """``--method-option`` reaches ACP's stiffness across the tool axis, in rotation and its
    offset bound; the defaults are the method's own; a negative or unknown one is refused."""
    from scp_wbc.config import ConfigError
    from scp_wbc.eval.episode import TrialSetup, method_config, method_kwargs
    from scp_wbc.methods.acp import ACPMethod
    from scp_wbc.methods.registry import make_method

    default = ACPMethod()
    cfg = method_config("acp", [])
    assert (cfg.tangential_stiffness, cfg.rotational_stiffness, cfg.max_offset) == (default.k_t, default.k_rot,
                                                                                   default.max_offset)
    cfg = method_config("acp", ["tangential_stiffness=800", "rotational_stiffness=20", "max_offset=0.03"])
    m = make_method("acp", **method_kwargs(TrialSetup(task=None, robot=None, method_name="acp", method_config=cfg)))
    assert (m.k_t, m.k_rot, m.max_offset) == (800.0, 20.0, 0.03)
    for bad in ("tangential_stiffness=-1", "rotational_stiffness=-5", "max_offset=-0.1"):
        with pytest.raises(ConfigError, match=bad.split("=")[0]):
            method_config("acp", [bad])
    with pytest.raises(ConfigError, match="unknown key"):
        method_config("acp", ["tangential=800"])


def test_acp_settings_come_from_the_task_file_under_method_options(tmp_path):
    """A task file's ``acp:`` section replaces ACPConfig's defaults; ``--method-option`` goes on top
    of it; a bad key or value in the section fails when the task is read, naming the section."""
    import yaml

    from scp_wbc.config import ConfigError
    from scp_wbc.eval.episode import TrialSetup, method_config, method_kwargs
    from scp_wbc.methods.registry import make_method
    from scp_wbc.paths import resolve_task_file
    from scp_wbc.sim.task import load_task, task_from_dict

    data = yaml.safe_load(resolve_task_file("whiteboard").read_text())
    assert "acp" not in data
    plain = task_from_dict(dict(data), "whiteboard.yaml")
    assert method_config("acp", [], plain).tangential_stiffness == 1500.0
    task = task_from_dict({**data, "acp": {"tangential_stiffness": 3000.0}}, "stiff.yaml")
    cfg = method_config("acp", [], task)
    assert (cfg.tangential_stiffness, cfg.rotational_stiffness, cfg.max_offset) == (3000.0, 60.0, 0.05)
    m = make_method("acp", **method_kwargs(TrialSetup(task=task, robot=None, method_name="acp", method_config=cfg)))
    assert m.k_t == 3000.0
    cfg = method_config("acp", ["max_offset=0.02"], task)
    assert (cfg.tangential_stiffness, cfg.max_offset) == (3000.0, 0.02)
    assert method_config("acp", ["tangential_stiffness=800"], task).tangential_stiffness == 800.0
    assert task.acp.tangential_stiffness == 3000.0 and task.acp.max_offset == 0.05  # left as it was
    for section, match in (({"tangential": 3000.0}, "acp.tangential"), ({"max_offset": -0.01}, "acp.max_offset"),
                           ("stiff", "'acp': expected a mapping")):
        with pytest.raises(ConfigError, match=match):
            task_from_dict({**data, "acp": section}, "bad.yaml")
    path = tmp_path / "stiff.yaml"
    path.write_text(yaml.safe_dump({**data, "acp": {"rotational_stiffness": 30.0}}))
    assert method_config("acp", [], load_task(path)).rotational_stiffness == 30.0
    # the free-form surface stiffens ACP across the tool's axis; the other two tasks keep the default
    assert [method_config("acp", [], load_task(t)).tangential_stiffness
            for t in ("whiteboard", "freeform", "windscreen")] == [1500.0, 3000.0, 1500.0]


@pytest.mark.parametrize("option", ["free_distanc=[0.01,0.05]", "free_distance=wide", "novalue"])
def test_bad_method_option_is_one_line_exit_2(option, tmp_path, capsys):
    out = tmp_path / "r"
    rc = main(["run", "--method", "scp", "--method-option", option, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--method-option" in err[0]
    assert not out.exists()  # rejected before anything is loaded or written


def test_the_policy_observes_the_tool_pose_its_method_hands_it():
    """The runner builds the policy's observation from ``Method.observed_tool_pose`` (SCP's
    ``observe_registered`` takes the pose back onto the demonstrated surface there)."""
    from scp_wbc.eval.runner import ClosedLoop, LoopConfig, StageTimer
    from scp_wbc.methods import make_method
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.task import load_task

    method = make_method("dp")
    lift = np.eye(4)
    lift[:3, 3] = [0.0, 0.0, 0.01]
    method.observed_tool_pose = lambda pose: lift @ pose
    cl = ClosedLoop(load_task("whiteboard"), load_robot("iiwa14"), method, policy=object(),
                    loop=LoopConfig(time_budget=0.1, render=False))
    cl._build(0)
    cl._force_est = 0.0
    obs = cl._observe(StageTimer(), None)
    measured = cl.plant.tool_pose()
    np.testing.assert_allclose(obs.tool_pos, measured[:3, 3] + [0.0, 0.0, 0.01], atol=1e-12)
    np.testing.assert_array_equal(obs.joint_pos, cl.plant.q)
