"""The whole pipeline end to end on a tiny budget.

Two short scripted-operator demonstrations -> zarr replay buffer -> a tiny diffusion policy
(one policy, ACP's extra channels included) -> the demonstrations' surface prior -> one short
closed-loop episode per method (scp, dp, mdp, acp, expert). Every method must produce a
finite run log that respects the robot's torque, joint-position and velocity limits, and
finite metrics.
"""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pytest
import torch

torch.set_num_threads(1)

METHODS = ("scp", "dp", "mdp", "acp", "expert")
CAM = "front"
SIZE = (48, 48)


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    from scp_wbc.data.replay_buffer import ReplayBuffer, demos_schema
    from scp_wbc.expert.episode import EpisodeConfig, ExpertMethod, run_episode
    from scp_wbc.methods.demo_prior import fit_demo_prior
    from scp_wbc.policy.config import apply_overrides, preset
    from scp_wbc.policy.train import train
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.task import load_task

    tmp = tmp_path_factory.mktemp("pipeline")
    task = load_task("whiteboard")
    task.cameras.names = [CAM]
    task.cameras.size = SIZE
    robot = load_robot("iiwa14")
    data = tmp / "demos.zarr"
    attrs = {"task": "whiteboard", "robot": "iiwa14", "camera_names": [CAM], "image_size": list(SIZE),
             "camera_fovy_deg": task.cameras.fovy_deg, "camera_framing": task.cameras.framing,
             "low_dim_hz": 120, "image_hz": 10}
    rb = ReplayBuffer.create(data, attrs, demos_schema(robot.n, [CAM], SIZE))
    for seed in range(2):
        r = run_episode(task, robot, ExpertMethod(), seed=seed, config=EpisodeConfig(time_budget=5.0))
        rb.append_episode(r.low_dim, r.images, r.obs_time, r.obs_index, meta={"seed": seed})
    cfg = apply_overrides(preset("cpu"), [
        f"encoder.cameras=[{CAM}]", f"encoder.image_size=[{SIZE[0]},{SIZE[1]}]", "encoder.crop=[40,40]",
        "encoder.width=8", "encoder.num_keypoints=8", "encoder.feature_dim=16", "encoder.proprio_hidden=32",
        "encoder.proprio_dim=16", "denoiser.down_dims=[16,32]", "denoiser.step_embed_dim=16",
        "diffusion.inference_steps=4", "train.steps=20", "train.batch_size=8", "train.val_every=1000",
        "train.ckpt_every=1000", "train.warmup_steps=5", "train.val_fraction=0.0"])
    ckpt = tmp / "tiny.pt"
    train(data, cfg, ckpt, seed=0, progress=False)
    prior = fit_demo_prior(data)
    prior.save(ckpt.with_suffix(""))
    return task, robot, ckpt, prior


def _run(pipeline, method, budget=2.5):
    from scp_wbc.eval.episode import load_setup, run_trial
    from scp_wbc.eval.runner import LoopConfig

    task, robot, ckpt, _ = pipeline
    setup = load_setup(task, robot, method, checkpoint=ckpt)
    return run_trial(setup, seed=1, loop=LoopConfig(time_budget=budget, latency=0.05))


def test_prior_from_demonstrations(pipeline):
    _, _, _, prior = pipeline
    # the sponge pushes with the task's 10 N reference in the demonstrations
    assert 3.0 < prior.force_ref < 25.0
    assert prior.n_points > 50
    # the whiteboard is the plane z = 0.15 m; the tool point sits a few mm into the sponge
    p = prior.surface.point(np.array([[0.0, 0.0]]))
    assert abs(float(p[0, 2]) - 0.15) < 0.02


@pytest.mark.parametrize("method", METHODS)
def test_method_runs_within_limits(pipeline, method):
    from scp_wbc.eval.metrics import trial_metrics

    task, robot, _, _ = pipeline
    log, result = _run(pipeline, method)
    assert log.n_samples > 10
    for name in ("q", "dq", "tau", "tool_pos", "tool_quat", "force_est", "force_gt"):
        assert np.all(np.isfinite(getattr(log, name))), name
    # limits: applied torque within the effort limits always; joints inside their range and
    # speeds within the velocity limits until an unsafe event ends the trial (10 % allowance on
    # speed: an impact on the surface can push the measured velocity past the commanded bound)
    assert np.all(np.abs(log.tau) <= robot.tau_max * (1 + 1e-6) + 1e-9)
    t_end = min([e["time"] for e in log.events], default=np.inf)
    ok = log.time < t_end - 0.02
    assert ok.sum() > 10
    assert np.all(log.q[ok] >= robot.q_min - 1e-3) and np.all(log.q[ok] <= robot.q_max + 1e-3)
    assert np.all(np.abs(log.dq[ok]) <= 1.1 * robot.v_max)
    m = trial_metrics(log)
    for v in (m.sae_pos_mm, m.sae_ori_deg, m.peak_acc, m.peak_force):
        assert v is None or np.isfinite(v) or np.isnan(v)
    assert np.isfinite(m.peak_acc) and np.isfinite(m.peak_force)
    assert result.sim_time > 0.3
    assert "controller" in result.timing and "plant" in result.timing
    if method != "expert":
        # the policy ran, and every segment took over after its request (latency accounted)
        assert result.timing["policy"]["calls"] >= 1
        for seg in result.log.segments:
            assert seg["t_active"] > seg["t_request"]
            # take-over after T_a steps: lead (0.1 s) > the fixed 0.05 s latency
            assert seg["t_active"] - seg["t_request"] == pytest.approx(0.1, abs=1.5e-3)
        starts = [s["t_active"] for s in result.log.segments]
        assert np.allclose(np.diff(starts), 0.8, atol=1.5e-3)  # T_a = 8 policy steps per segment
    if method == "scp":
        assert "mapping" in result.timing and "dmp_fit" in result.timing
    # what the policy's camera showed of the stain left at the end (2.5 s: the board is not clean)
    assert not result.clean
    if method == "expert":
        assert "residue_views" not in log.meta and m.residue_px is None  # it renders nothing
    else:
        (view,) = log.meta["residue_views"]
        assert view["camera"] == CAM and 0 <= view["in_crop"] <= view["pixels"] <= SIZE[0] * SIZE[1]
        assert m.residue_px == view["in_crop"]


def test_expert_cleans_a_stain_in_closed_loop(pipeline):
    """The scripted operator under the same runner removes stain cells (the loop is wired)."""
    log, result = _run(pipeline, "expert", budget=6.0)
    assert log.stains_remaining[-1] < log.stains_remaining[0] or result.clean


def test_a_learned_trial_at_a_fixed_latency_repeats_tick_for_tick(pipeline):
    """What ``run --from-eval`` relies on: the same seed and a fixed latency give the same episode
    (policy sampling, plant, controller), and the log keeps each segment's intents and SCP's
    mapping of them."""
    a, _ = _run(pipeline, "scp", budget=1.7)
    b, _ = _run(pipeline, "scp", budget=1.7)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.ref_pos, b.ref_pos)
    segs = [s for s in a.meta["segments"] if "intents" in s]
    same = [(s["intents"], s["mapped"]) for s in b.meta["segments"] if "intents" in s]
    assert len(segs) >= 2 and [(s["intents"], s["mapped"]) for s in segs] == same
    for s in segs:
        # the intents after the take-over are mapped (the first is due before it)
        assert np.asarray(s["intents"]).shape == (16, 3) and 8 <= np.asarray(s["mapped"]).shape[0] <= 16
    mp = np.asarray(segs[-1]["mapped"])
    assert np.all(np.isfinite(mp)) and np.max(np.abs(mp[:, 2] - 0.15)) < 0.1  # near the board at z = 0.15 m


def test_slow_inference_delays_the_take_over_without_stalling(pipeline):
    """A 0.25 s inference (longer than the 0.1 s lead): segments take over 0.25 s after their
    request, the running one keeps the controller fed meanwhile, and requests stay T_a apart."""
    from scp_wbc.eval.episode import load_setup, run_trial
    from scp_wbc.eval.runner import LoopConfig

    task, robot, ckpt, _ = pipeline
    setup = load_setup(task, robot, "mdp", checkpoint=ckpt)
    log, result = run_trial(setup, seed=1, loop=LoopConfig(time_budget=2.0, latency=0.25, stop_on_unsafe=False))
    segs = result.log.segments
    assert len(segs) >= 2
    for s in segs:
        assert s["t_active"] - s["t_request"] == pytest.approx(0.25, abs=1.5e-3)
    assert np.allclose(np.diff([s["t_request"] for s in segs]), 0.8, atol=1.5e-3)
    # the reference never jumps at a hand-over (the new segment starts at the running reference)
    ref = np.asarray(result.log.ref_pos)
    step = np.linalg.norm(np.diff(ref, axis=0), axis=1)
    assert step.max() < 0.01  # < 1 cm between 120 Hz samples


def test_prior_command_writes_beside_the_checkpoint(pipeline, tmp_path, capsys):
    from scp_wbc.cli import main
    from scp_wbc.methods.demo_prior import DemoPrior

    _, _, ckpt, prior = pipeline
    target = tmp_path / "other.pt"
    assert main(["prior", "--demos", str(ckpt.parent / "demos.zarr"), "--checkpoint", str(target)]) == 0
    loaded = DemoPrior.load(tmp_path / "other")
    assert loaded.force_ref == pytest.approx(prior.force_ref)
    assert "RMS residual" in capsys.readouterr().out


def test_a_policy_refuses_a_task_rendered_from_other_camera_placements(pipeline):
    """The checkpoint records the camera placement of its training images; a task whose fixed
    cameras stand elsewhere (here: farther, ``cameras.framing``) is refused with the key named."""
    import copy

    from scp_wbc.eval.episode import load_setup
    from scp_wbc.policy.checkpoint import CheckpointError, load_checkpoint

    task, robot, ckpt, _ = pipeline
    framing = task.cameras.framing
    assert load_checkpoint(ckpt).extra["cameras"] == {"fovy_deg": task.cameras.fovy_deg, "framing": framing}
    moved = copy.deepcopy(task)
    moved.cameras.framing = framing + 0.25
    with pytest.raises(CheckpointError, match=rf"cameras.framing: {framing:g} -> {framing + 0.25:g}"):
        load_setup(moved, robot, "dp", checkpoint=ckpt)
    assert load_setup(task, robot, "dp", checkpoint=ckpt).policy is not None


def test_an_evaluation_runs_and_records_its_inference_steps(pipeline, tmp_path):
    """``--inference-steps``: the learned methods' policy runs that many DDIM steps, the evaluation
    records them and refuses to resume under others; a method without a policy refuses them."""
    from scp_wbc.config import ConfigError
    from scp_wbc.eval.episode import load_setup
    from scp_wbc.eval.loop_eval import EvalSpec, evaluate, load_spec

    task, robot, ckpt, _ = pipeline
    setup = load_setup(task, robot, "dp", checkpoint=ckpt, inference_steps=2)
    assert setup.policy.cfg.diffusion.inference_steps == 2 and len(setup.policy.infer_scheduler.timesteps) == 2
    assert load_setup(task, robot, "dp", checkpoint=ckpt).policy.cfg.diffusion.inference_steps == 4
    with pytest.raises(ConfigError, match="runs no policy"):
        load_setup(task, robot, "expert", inference_steps=2)
    with pytest.raises(ConfigError, match="inference_steps"):
        load_setup(task, robot, "dp", checkpoint=ckpt, inference_steps=101)
    base = dict(task="whiteboard", robot="iiwa14", method="dp", groups=1, trials=1, checkpoint=str(ckpt),
                time_budget=0.3, latency=0.05, keep_logs_per_group=0)
    for method, steps, match in (("dp", 0, "inference_steps"), ("expert", 2, "runs no policy")):
        with pytest.raises(ConfigError, match=match):  # refused before the directory is made
            evaluate(EvalSpec(**dict(base, method=method), inference_steps=steps), tmp_path / "bad", progress=False)
        assert not (tmp_path / "bad").exists()
    rec = evaluate(EvalSpec(**base, inference_steps=2), tmp_path, progress=False)
    assert rec["config"]["inference_steps"] == 2 and load_spec(tmp_path).inference_steps == 2
    with pytest.raises(ValueError, match="inference steps 2"):
        evaluate(EvalSpec(**base), tmp_path, progress=False)
    lines = (tmp_path / "trials.jsonl").read_text().splitlines()
    assert len(lines) == 1
    assert evaluate(EvalSpec(**base, inference_steps=2), tmp_path, progress=False)["config"]["inference_steps"] == 2
    assert (tmp_path / "trials.jsonl").read_text().splitlines() == lines  # resumed: nothing re-run


def test_an_evaluation_runs_and_records_its_action_horizon(pipeline, tmp_path):
    """``--action-horizon``: the runner requests an inference every N policy steps, the evaluation
    records N and refuses to resume under another; N out of range or for a method without a policy
    is refused before anything is written, and the defaults asked by name record as the defaults."""
    from scp_wbc.config import ConfigError
    from scp_wbc.eval.episode import check_policy_settings, load_setup
    from scp_wbc.eval.log import RunLog
    from scp_wbc.eval.loop_eval import EvalSpec, evaluate, load_spec

    task, robot, ckpt, _ = pipeline
    assert check_policy_settings("dp", ckpt, 4, 8) == (None, None)  # the checkpoint's steps, the runner's T_a
    assert check_policy_settings("dp", ckpt, 3, 16) == (3, 16)
    for bad in (1, 17, 2.5):
        with pytest.raises(ConfigError, match="action_horizon"):
            load_setup(task, robot, "dp", checkpoint=ckpt, action_horizon=bad)
    with pytest.raises(ConfigError, match="action horizon: method 'expert' runs no policy"):
        load_setup(task, robot, "expert", action_horizon=4)
    base = dict(task="whiteboard", robot="iiwa14", method="dp", groups=1, trials=1, checkpoint=str(ckpt),
                time_budget=1.5, latency=0.05, keep_logs_per_group=1)
    with pytest.raises(ConfigError, match="action_horizon"):
        evaluate(EvalSpec(**base, action_horizon=17), tmp_path / "bad", progress=False)
    assert not (tmp_path / "bad").exists()
    requests = {}
    for horizon in (2, 8):
        out = tmp_path / f"ta{horizon}"
        rec = evaluate(EvalSpec(**base, action_horizon=horizon), out, progress=False)
        recorded = None if horizon == 8 else horizon
        assert rec["config"]["action_horizon"] == recorded and load_spec(out).action_horizon == recorded
        segs = RunLog.load(out / "logs" / "g0_t0.npz").meta["segments"]
        requests[horizon] = [round(s["t_request"], 3) for s in segs]
    # after the 0.3 s settle: one request every N * 0.1 s while the 1.5 s budget lasts
    assert requests[2] == pytest.approx([0.3, 0.5, 0.7, 0.9, 1.1, 1.3])
    assert requests[8] == pytest.approx([0.3, 1.1])
    with pytest.raises(ValueError, match="action horizon 2"):
        evaluate(EvalSpec(**base), tmp_path / "ta2", progress=False)
    assert evaluate(EvalSpec(**base), tmp_path / "ta8", progress=False)["config"]["action_horizon"] is None


def test_a_trial_replays_with_its_evaluations_inference_steps_and_action_horizon(pipeline, tmp_path, capsys):
    from scp_wbc.cli import main
    from scp_wbc.eval.loop_eval import EvalSpec, evaluate

    _, _, ckpt, _ = pipeline
    evaluate(EvalSpec(task="whiteboard", robot="iiwa14", method="dp", groups=1, trials=1, checkpoint=str(ckpt),
                      time_budget=0.3, latency=0.05, keep_logs_per_group=0, inference_steps=2),
             tmp_path / "ev", progress=False)
    for extra, steps, horizon in (([], 2, None), (["--inference-steps", "3"], 3, None),
                                  (["--action-horizon", "4"], 2, 4), (["--action-horizon", "8"], 2, None)):
        out = tmp_path / f"run{len(list(tmp_path.glob('run*')))}"
        assert main(["run", "--from-eval", str(tmp_path / "ev"), "--trial", "0", "0", "--no-replay",
                     "--out", str(out), *extra]) == 0
        said = capsys.readouterr().out
        config = json.loads((out / "results.json").read_text())[0]["config"]
        assert config["inference_steps"] == steps and config["action_horizon"] == horizon
        assert ("with --inference-steps 3" in said) == (steps == 3)
        assert ("with --action-horizon 4" in said) == (horizon == 4)
        assert ("--action-horizon 8" in said) is False  # the default by name is no change
        assert ("same outcome as the evaluation's record" in said) == (extra in ([], ["--action-horizon", "8"]))
