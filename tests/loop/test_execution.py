"""Execution methods on identical noisy intents (a replayed operator run): what SCP adds over DP.

The intents are a recorded scripted-operator run plus 4 mm noise per intent and 4 mm per
prediction, i.e. a policy that is right on average but random from sample to sample. DP
executes them as they come and jumps at every hand-over; SCP maps them on the surface model
fitted from the same run and rolls out DMPs from the running state, and regulates the force.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pytest


@pytest.fixture(scope="module")
def runs():
    from scp_wbc.eval.metrics import trial_metrics
    from scp_wbc.eval.runner import ClosedLoop, LoopConfig, to_run_log
    from scp_wbc.methods import make_method
    from scp_wbc.methods.demo_prior import DemoPrior
    from scp_wbc.methods.replay_policy import ReplayPolicy
    from scp_wbc.robot import load_robot
    from scp_wbc.sim.stains import StainField
    from scp_wbc.sim.task import load_task
    from scp_wbc.surface import SurfaceModel

    task = load_task("whiteboard")
    robot = load_robot("iiwa14")

    def stains():
        return StainField.from_spec(task.stains, task.surface.size, np.random.default_rng(1))

    expert = to_run_log(ClosedLoop(task, robot, make_method("expert"), loop=LoopConfig(time_budget=14.0))
                        .run(stains(), seed=1))
    budget = float(expert.time[-1])
    m = expert.in_contact & (expert.force_est > 1.0)
    prior = DemoPrior(SurfaceModel.fit(expert.tool_pos[m], expert.tool_quat[m]),
                      float(np.median(expert.force_est[m])), int(m.sum()))
    out = {}
    for name in ("dp", "scp"):
        policy = ReplayPolicy(expert, noise=0.004, offset_noise=0.004, seed=5)
        method = make_method(name, **({"prior": prior} if name == "scp" else {}))
        loop = LoopConfig(time_budget=budget, latency=0.05)
        res = ClosedLoop(task, robot, method, policy, loop=loop).run(stains(), seed=1)
        log = to_run_log(res)
        out[name] = (log, trial_metrics(log), res)
    return out, prior


def test_scp_is_smoother_than_dp(runs):
    """DP's jumps at every hand-over show as jitter (mean acceleration, curvature).

    The single peak is not compared here: over the policy-noise seeds 5 to 8 DP's peak is 5.2 to
    6.5 m/s^2 and SCP's 5.1 to 9.5, SCP's coming from one lift-off each, where the surface model
    fitted from this one operator run is extrapolated beyond the region it saw and force
    regulation holds the sponge down until the reference is far above the board. The
    evaluations' peak accelerations (100 demonstrations per surface model) are in results/.

    The friction feed-forward (on by default) lets the sponge follow SCP's reference where the
    sliding friction had smoothed its motion: SCP's mean acceleration here is 1.01 m/s^2 against
    DP's 1.60 with it, 0.85 against 1.59 without (fading it out at low sliding speed, where the
    friction flips sign, still gives 0.96: the stroke reversals are not where it comes from). The
    primitive's bend limit (``primitive.max_accel``, off by default) at 3 m/s^2 takes it to 0.81
    (seeds 6 to 8: 0.85 to 0.92 against DP's 1.49 to 1.57, and 0.96 to 1.03 without the limit),
    but not the lift-off peaks (SCP 6.1 to 8.2 m/s^2 there). The bound on it is 0.7 x DP's;
    curvature stays at about a third of DP's."""
    out, _ = runs
    dp, scp = out["dp"][1], out["scp"][1]
    assert np.isfinite(dp.peak_acc) and np.isfinite(scp.peak_acc)
    assert scp.mean_acc < 0.7 * dp.mean_acc, (scp.mean_acc, dp.mean_acc)
    assert scp.curvature_p95 < 0.6 * dp.curvature_p95, (scp.curvature_p95, dp.curvature_p95)


def test_scp_regulates_the_demonstrated_force(runs):
    out, prior = runs
    log = out["scp"][0]
    f = log.force_gt[log.in_contact]
    assert f.size > 100
    assert abs(float(np.median(f)) - prior.force_ref) < 3.0
    assert out["scp"][1].unsafe_events == 0
