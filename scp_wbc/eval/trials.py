"""Trials as in the paper: groups with a fixed stain layout, several trials each (5 x 20).

Group ``g`` of an evaluation with seed ``S`` draws its stain layout from seed ``(S, g)``; trial
``k`` of the group runs with episode seed ``(S, g, k)`` (operator choices, sensor noise), so
trials of a group differ only in the method's own randomness.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from scp_wbc.config import ConfigError
from scp_wbc.eval.log import RunLog
from scp_wbc.eval.metrics import TrialMetrics, aggregate, trial_metrics


class TrialsError(ConfigError):
    """Bad trial arguments."""


#: name -> builder(**options) -> method factory (a zero-argument callable returning a fresh method)
EVAL_METHODS: dict[str, Callable[..., Callable[[], Any]]] = {}


def register_eval_method(name: str, builder: Callable[..., Callable[[], Any]]) -> None:
    """Make ``--method name`` available to ``scp-wbc eval``."""
    EVAL_METHODS[name] = builder


def _expert_builder(**_: Any) -> Callable[[], Any]:
    from scp_wbc.expert.episode import ExpertMethod

    return lambda: ExpertMethod()


register_eval_method("expert", _expert_builder)


def group_seed(seed: int, group: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(group)]).generate_state(1)[0])


def trial_seed(seed: int, group: int, trial: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(group), int(trial)]).generate_state(1)[0])


def group_layout(task: Any, seed: int, group: int) -> list[Any]:
    """The stain layout (StainShapes, surface-local) of group ``group`` of an evaluation with
    seed ``seed``, drawn from ``group_seed(seed, group)`` on ``task``'s surface."""
    from scp_wbc.sim.stains import generate_stains

    return generate_stains(task.stains, task.surface.size, np.random.default_rng(group_seed(seed, group)),
                           task.source)


@dataclass
class TrialsResult:
    """Per-trial metrics (groups x trials), the aggregate and (optionally) the run logs."""

    metrics: list[list[TrialMetrics]]
    summary: dict[str, Any]
    logs: list[list[RunLog]] = field(default_factory=list)
    layouts: list[list[dict[str, Any]]] = field(default_factory=list)


def run_trials(method_factory: Callable[[], Any], task: Any, robot: Any, *, groups: int = 5, trials: int = 20,
               seed: int = 0, episode_config: Any = None, keep_logs: bool = False,
               log_dir: str | Path | None = None,
               on_trial: Callable[[int, int, TrialMetrics], None] | None = None) -> TrialsResult:
    """Run ``groups`` x ``trials`` episodes of a method and compute the paper's metrics.

    Args:
        method_factory: returns a fresh method (see :class:`scp_wbc.expert.episode.Method`).
        task: TaskConfig; robot: RobotModel.
        groups, trials: group count (fixed layout each) and trials per group (>= 1).
        seed: evaluation seed.
        episode_config: :class:`~scp_wbc.expert.episode.EpisodeConfig` (default: no images).
        keep_logs: keep the run logs in the result; log_dir: also save each as ``g{g}_t{k}.npz``.
        on_trial: called after each trial with (group, trial, metrics).
    """
    from scp_wbc.expert.episode import EpisodeConfig, prepare_robot_and_plant, run_episode, start_configuration
    from scp_wbc.sim.stains import layout_to_json

    if groups < 1 or trials < 1:
        raise TrialsError(f"groups and trials must be >= 1, got groups={groups}, trials={trials}")
    cfg = episode_config or EpisodeConfig(images=False)
    plant = prepare_robot_and_plant(robot, task, seed, cfg.torque_noise_std, render=cfg.images)
    q0 = start_configuration(robot, task)
    out = TrialsResult(metrics=[], summary={})
    try:
        for g in range(groups):
            layout = group_layout(task, seed, g)
            out.layouts.append(layout_to_json(layout))
            ms, ls = [], []
            for k in range(trials):
                res = run_episode(task, robot, method_factory(), seed=trial_seed(seed, g, k), layout=layout,
                                  config=cfg, plant=plant, q0=q0)
                m = trial_metrics(res.log)
                ms.append(m)
                if keep_logs:
                    ls.append(res.log)
                if log_dir is not None:
                    res.log.save(Path(log_dir) / f"g{g}_t{k}.npz")
                if on_trial is not None:
                    on_trial(g, k, m)
            out.metrics.append(ms)
            if keep_logs:
                out.logs.append(ls)
    finally:
        plant.close()
    out.summary = aggregate(out.metrics)
    return out
