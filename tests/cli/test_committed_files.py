"""The committed checkpoints against the task files and the Makefile recipe that makes them.

``make demos checkpoints`` documents how each file in ``checkpoints/`` was made (episodes,
training stages, cameras). These tests run that recipe with the commands replaced by ``echo`` and
check that what it would make is what is committed, that each checkpoint is a deployment copy under
20 MB trained on the views its task file renders, and that SCP's demonstration prior sits beside it.
"""

from __future__ import annotations

import math
import re
import subprocess

import numpy as np
import pytest

from scp_wbc.paths import checkpoints_dir, repo_root
from scp_wbc.sim.cameras import placement_mismatch

TASKS = ("whiteboard", "freeform", "windscreen")


@pytest.fixture(scope="module")
def default_plan() -> dict[str, dict]:
    """Per task, what ``make demos checkpoints`` makes with its defaults."""
    return _per_task(_recipe())


def _recipe(*args: str) -> list[str]:
    """The commands ``make demos checkpoints`` would run, echoed (no environment is needed)."""
    out = subprocess.run(["make", "-s", "--no-print-directory", "demos", "checkpoints", "SCP=echo", "PY=echo",
                          "STAMP=", *args], cwd=repo_root(), capture_output=True, text=True, check=True, timeout=60)
    return out.stdout.splitlines()


def _per_task(lines: list[str]) -> dict[str, dict]:
    """Per task: the episodes of the dataset its last training stage reads (a merge counts its
    sources'), every stage's steps and torch threads in order, and the cameras of the last stage."""
    plan: dict[str, dict] = {t: {"episodes": None, "stages": [], "threads": [], "cameras": None} for t in TASKS}
    made: dict[str, tuple[str, int]] = {}  # dataset path -> (task, episodes)
    for line in lines:
        if line.startswith("demos "):
            out = re.search(r"--out (\S+)", line).group(1)
            made[out] = (re.search(r"--task (\S+)", line).group(1), int(re.search(r"--episodes (\d+)", line).group(1)))
        elif line.startswith("demos-merge "):
            sources, out = re.fullmatch(r"demos-merge (.+) --out (\S+)", line).groups()
            parts = [made[src] for src in sources.split()]
            assert len({task for task, _ in parts}) == 1, line
            made[out] = (parts[0][0], sum(n for _, n in parts))
        elif line.startswith("train "):
            t, episodes = made[re.search(r"--data (\S+)", line).group(1)]
            plan[t]["episodes"] = episodes
            plan[t]["stages"].append(int(re.search(r"--steps (\d+)", line).group(1)))
            plan[t]["threads"].append(int(re.search(r"--threads (\d+)", line).group(1)))
            plan[t]["cameras"] = re.search(r"encoder\.cameras=\[([^\]]*)\]", line).group(1).replace(" ", "").split(",")
    return plan


#: torch threads of each training stage the committed files went through (results/README.md:
#: sections 2, 9, 10 and 20, the fine-tunes of sections 54, 56 and 57, the second ones of sections
#: 59 and 60). Runs on 1 and on 2 threads part in the last bits within a few steps, so the recipe
#: must use the same counts to give the files.
COMMITTED_THREADS = {"whiteboard": [2, 2, 2, 2, 2], "freeform": [1, 2, 2], "windscreen": [1, 2, 2]}


def test_the_make_recipe_trains_on_the_thread_counts_of_the_committed_files(default_plan):
    for t in TASKS:
        assert default_plan[t]["threads"] == COMMITTED_THREADS[t], t
        ck_threads = _checkpoint_threads(t)
        if ck_threads is not None:  # a file trained since the thread count is recorded
            assert default_plan[t]["threads"][-1] == ck_threads, t


def _checkpoint_threads(task: str) -> int | None:
    """Thread count of the last run of the committed file's last stage, where its history records it."""
    from scp_wbc.policy.checkpoint import load_checkpoint

    rows = load_checkpoint(checkpoints_dir() / f"{task}-iiwa14.pt").extra.get("history", {}).get("threads")
    return int(rows[-1][1]) if rows else None


def test_the_make_recipe_overrides_apply_to_every_task():
    plan = _per_task(_recipe("EPISODES=7", "STEPS=30 60"))
    for t in TASKS:
        assert plan[t]["episodes"] == 7 and plan[t]["stages"] == [30, 60]


OLD_CONTROLLER = ("singularity.active=false", "approach_limit.active=false", "limits.external_torque=false",
                  "limits.working_range=false")


def test_the_make_recipe_records_demonstrations_with_the_committed_controller():
    """The committed datasets were recorded with the alignment target taken as still and no
    friction feed-forward; the free-form and windscreen ones also before the singularity damping,
    the approach limit, the joint limit's external torque and the working range existed."""
    from scp_wbc.eval.loop_eval import resolved_controller

    recorded = [(re.search(r"--task (\S+)", line).group(1), re.findall(r"--controller-option (\S+)", line))
                for line in _recipe() if line.startswith("demos ")]
    assert sorted({task for task, _ in recorded}) == sorted(TASKS)
    for task, opts in recorded:
        assert {"normal_alignment.follow_reference=false", "force.friction_compensation=0"} <= set(opts)
        if task == "whiteboard":  # recorded later: today's controller gives its episodes bit for bit
            assert not set(OLD_CONTROLLER) & set(opts)
        else:
            assert set(OLD_CONTROLLER) <= set(opts)
    options = dict(recorded)
    # a task's later datasets (the recovery sets) are recorded under its first one's controller
    assert all(opts == options[task] for task, opts in recorded)
    windscreen = resolved_controller("windscreen", options["windscreen"])
    assert not windscreen["singularity"]["active"] and not windscreen["approach_limit"]["active"]
    assert not windscreen["limits"]["external_torque"] and not windscreen["limits"]["working_range"]


@pytest.mark.parametrize("task", TASKS)
def test_committed_checkpoint_is_what_the_make_recipe_makes(task, default_plan):
    from scp_wbc.methods.demo_prior import DemoPrior
    from scp_wbc.policy.checkpoint import load_checkpoint
    from scp_wbc.sim.task import load_task

    plan = default_plan[task]
    path = checkpoints_dir() / f"{task}-iiwa14.pt"
    assert path.is_file(), f"{path} is not committed"
    assert path.stat().st_size < 20 * 2**20
    ck = load_checkpoint(path)
    # a deployment copy: EMA weights as the model, no optimiser state
    assert ck.ema_policy is None and ck.optimizer is None
    assert ck.step == plan["stages"][-1] == ck.extra["exported_from_step"]
    assert len(ck.extra["train_episodes"]) + len(ck.extra["val_episodes"]) == plan["episodes"]
    assert not set(ck.extra["train_episodes"]) & set(ck.extra["val_episodes"])
    assert list(ck.config.encoder.cameras) == plan["cameras"]
    spec = load_task(task)
    assert set(ck.config.encoder.cameras) <= set(spec.cameras.names)
    assert placement_mismatch(ck.extra.get("cameras"), spec) == []
    # SCP's prior: the force reference inside the task's band, and a surface model that is this
    # task's surface (at the demonstrated contact points: within the tool's compression of it,
    # and normals within 10 deg)
    prior = DemoPrior.load(path.with_suffix(""))
    lo, hi = spec.contact.force_band
    assert math.isfinite(prior.force_ref) and lo <= prior.force_ref <= hi
    uv = prior.surface.demo_chart_points
    assert len(uv) == prior.n_points > 1000
    true = spec.make_surface()
    x, y, dist = true.project(prior.surface.point(uv))
    assert np.all(np.abs(dist) < 0.012)
    cos = np.sum(prior.surface.normal(uv) * true.normal(x, y), axis=-1)
    assert np.all(cos > np.cos(np.radians(10.0)))
