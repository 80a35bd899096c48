"""One closed-loop trial from names: load task, robot, checkpoint and prior, build the method, run.

This is what ``scp-wbc run`` / ``demo`` / the evaluation of the learned methods call:
:func:`run_trial` returns the :class:`~scp_wbc.eval.log.RunLog` every metric reads (plus the
raw :class:`~scp_wbc.eval.runner.EpisodeResult`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from scp_wbc.config import ConfigError
from scp_wbc.eval.runner import ClosedLoop, Disturbances, EpisodeResult, LoopConfig, to_run_log
from scp_wbc.methods.registry import LEARNED, METHODS, UnknownMethodError, make_method


class MissingCheckpointError(FileNotFoundError):
    """No policy checkpoint fits the asked task and robot; the message names the commands that make one."""


def default_checkpoint(task: str, robot: str) -> Path:
    """``checkpoints/<task>-<robot>.pt`` in the project."""
    from scp_wbc.paths import checkpoints_dir

    return checkpoints_dir() / f"{Path(task).stem}-{Path(robot).stem}.pt"


def default_demos(task: str, robot: str) -> Path:
    """``data/<task>-<robot>.zarr`` in the project (where the documented ``demos`` command writes)."""
    from scp_wbc.paths import repo_root

    return repo_root() / "data" / f"{Path(task).stem}-{Path(robot).stem}.zarr"


def make_commands(task: str, robot: str) -> str:
    """The two commands that produce the default checkpoint for (task, robot)."""
    t, r = Path(task).stem, Path(robot).stem
    return (f"scp-wbc demos --task {task} --robot {robot} --out data/{t}-{r}.zarr && "
            f"scp-wbc train --data data/{t}-{r}.zarr --out checkpoints/{t}-{r}.pt")


def resolve_checkpoint(task: str, robot: str, checkpoint: str | Path | None) -> Path:
    """The checkpoint to use: the given path, else the committed default; raises with the fix."""
    path = Path(checkpoint) if checkpoint else default_checkpoint(task, robot)
    if not path.is_file():
        where = (f"{path}" if checkpoint
                 else f"{path} (the default for task {Path(task).stem}, robot {Path(robot).stem})")
        raise MissingCheckpointError(f"no policy checkpoint at {where}; make one with: {make_commands(task, robot)}")
    return path


@dataclass
class TrialSetup:
    """Everything loaded once for many trials of one (task, robot, method)."""

    task: Any
    robot: Any
    method_name: str
    policy: Any = None
    prior: Any = None
    checkpoint: Path | None = None
    method_config: Any = None  # the method's config (scp: SCPConfig), see :func:`method_config`
    inference_steps: int | None = None  # DDIM steps asked, None: the checkpoint's (asked by name too)
    action_horizon: int | None = None  # policy steps per inference asked, None: the runner's 8 (by name too)


def load_setup(task: Any, robot: Any, method: str, *, checkpoint: str | Path | None = None,
               demos: str | Path | None = None, ee_frame: str | None = None,
               method_options: list[str] | tuple[str, ...] = (), inference_steps: int | None = None,
               action_horizon: int | None = None) -> TrialSetup:
    """Load task, robot, policy (learned methods) and the demonstration prior (SCP).

    ``method_options``: ``KEY=VALUE`` overrides of the method's config (see :func:`method_config`),
    checked here before anything heavy is loaded. ``inference_steps``: DDIM steps per inference
    (None: the checkpoint's ``diffusion.inference_steps``; a learned method only).
    ``action_horizon``: only checked here (a learned method, within the policy's prediction
    horizon: :func:`check_action_horizon`); the runner's
    :attr:`~scp_wbc.eval.runner.LoopConfig.action_horizon` applies it. Both are kept in the setup,
    None where they equal the default (as :func:`check_policy_settings` gives them).

    ``task`` / ``robot``: a name in ``tasks/`` / ``robots/``, a YAML path, or an already loaded
    TaskConfig / RobotModel.
    """
    import torch

    from scp_wbc.robot import load_robot
    from scp_wbc.sim.task import load_task

    if method not in METHODS:
        raise UnknownMethodError(f"unknown method {method!r}; known: {', '.join(METHODS)}")
    _policy_method(method, inference_steps, action_horizon)
    task_cfg = load_task(task) if isinstance(task, (str, Path)) else task
    config = method_config(method, method_options, task_cfg)
    robot_model = load_robot(robot, ee_frame=ee_frame) if isinstance(robot, (str, Path)) else robot
    task_name = task if isinstance(task, (str, Path)) else task_cfg.name
    robot_name = robot if isinstance(robot, (str, Path)) else robot_model.name
    setup = TrialSetup(task=task_cfg, robot=robot_model, method_name=method,
                       method_config=config)
    if method in LEARNED:
        from scp_wbc.policy.checkpoint import CheckpointError, load_checkpoint
        from scp_wbc.sim.cameras import placement_mismatch

        setup.checkpoint = resolve_checkpoint(str(task_name), str(robot_name), checkpoint)
        # one intra-op thread: the 1 kHz loop shares the CPU, and the small cpu-config network
        # infers faster on one thread than on two contended ones
        torch.set_num_threads(int(os.environ.get("SCP_WBC_TORCH_THREADS", "1")))
        ck = load_checkpoint(setup.checkpoint)
        bad = placement_mismatch(ck.extra.get("cameras"), task_cfg)
        if bad:
            raise CheckpointError(f"{setup.checkpoint}: the policy was trained on images from other camera "
                                  f"placements than task {task_cfg.name!r} renders ({'; '.join(bad)}); run it "
                                  f"with the task file its demonstrations were made with")
        setup.policy = ck.deployed().eval()
        setup.inference_steps, setup.action_horizon = _apply_policy_settings(setup.policy, inference_steps,
                                                                             action_horizon)
        if method == "scp":
            from scp_wbc.methods.demo_prior import prior_for_checkpoint

            if demos is None:
                cand = default_demos(str(task_name), str(robot_name))
                demos = cand if cand.exists() else None
            setup.prior = prior_for_checkpoint(setup.checkpoint, demos)
    return setup


def _policy_method(method: str, inference_steps: int | None, action_horizon: int | None = None) -> None:
    asked = [name for name, v in (("inference steps", inference_steps), ("action horizon", action_horizon))
             if v is not None]
    if asked and method not in LEARNED:
        raise ConfigError(f"{' and '.join(asked)}: method {method!r} runs no policy (only {', '.join(LEARNED)} do)")


def check_action_horizon(action_horizon: int, pred_horizon: int) -> None:
    """Raise ConfigError unless the runner can execute ``action_horizon`` policy steps of each
    inference (T_a): a whole number above :attr:`~scp_wbc.eval.runner.LoopConfig.lead_steps` (the
    next inference is requested that many steps before the hand-over) and at most the policy's
    ``pred_horizon`` (T_p, the intents one inference gives)."""
    from scp_wbc.eval.runner import LoopConfig

    lead = LoopConfig.lead_steps
    if isinstance(action_horizon, bool) or not isinstance(action_horizon, int) \
            or not lead < action_horizon <= pred_horizon:
        raise ConfigError(f"action_horizon: expected a whole number of policy steps from {lead + 1} to the "
                          f"policy's pred_horizon {pred_horizon}, got {action_horizon!r}")


def check_policy_settings(method: str, checkpoint: str | Path | None, inference_steps: int | None = None,
                          action_horizon: int | None = None) -> tuple[int | None, int | None]:
    """Check what :func:`load_setup` and the runner would refuse (before an evaluation writes
    anything) and return ``(inference_steps, action_horizon)`` with a value that equals the default
    (the checkpoint's ``diffusion.inference_steps``; the runner's action horizon, 8) as None, so an
    evaluation asked for the default by name is the default's evaluation."""
    _policy_method(method, inference_steps, action_horizon)
    if checkpoint is None or (inference_steps is None and action_horizon is None):
        return inference_steps, action_horizon
    from scp_wbc.policy.checkpoint import load_checkpoint

    return _apply_policy_settings(load_checkpoint(checkpoint).deployed(), inference_steps, action_horizon)


def _apply_policy_settings(policy: Any, inference_steps: int | None,
                           action_horizon: int | None) -> tuple[int | None, int | None]:
    """Set ``inference_steps`` on ``policy`` and check ``action_horizon`` against it; both returned
    with a value equal to the default as None."""
    from scp_wbc.eval.runner import LoopConfig

    default_steps = policy.cfg.diffusion.inference_steps
    if inference_steps is not None:
        policy.set_inference_steps(inference_steps)
    if action_horizon is not None:
        check_action_horizon(action_horizon, policy.cfg.pred_horizon)
    return (None if inference_steps == default_steps else inference_steps,
            None if action_horizon == LoopConfig.action_horizon else action_horizon)


#: Method-config keys added since evaluations record the configuration they ran (``resolved.json``),
#: per method, each with the value under which the method runs as it did before the key existed. A
#: record without such a key ran with that value (:func:`scp_wbc.eval.loop_eval.read_resolved`); a
#: record of ``"method": null`` (ACP before ``ACPConfig``) ran with the method's defaults.
METHOD_ADDED_KEYS: dict[str, dict[str, object]] = {"scp": {}, "mdp": {}, "acp": {}}


def method_config(method: str, options: list[str] | tuple[str, ...], task: Any = None) -> Any:
    """The method's config with ``KEY=VALUE`` options applied on top; ``None`` when the method has
    no config.

    ``scp``: the task's section (``scp:`` in the task file) or :class:`~scp_wbc.methods.scp.SCPConfig`
    (e.g. ``free_distance=[0.03,0.06]`` or ``primitive.max_speed=0.3``); ``mdp``:
    :class:`~scp_wbc.methods.mdp.MDPConfig` (``primitive.KEY=VALUE`` only); ``acp``: the task's
    section (``acp:``) or :class:`~scp_wbc.methods.acp.ACPConfig` (e.g. ``tangential_stiffness=800``).

    Raises:
        ConfigError: options for a method without a config, or an unknown key / bad value.
    """
    from scp_wbc.config import apply_overrides

    if method == "mdp":
        from scp_wbc.methods.mdp import MDPConfig

        return apply_overrides(MDPConfig(), list(options), "--method-option") if options else MDPConfig()
    if method == "acp":
        from scp_wbc.methods.acp import ACPConfig as cls
    elif method == "scp":
        from scp_wbc.methods.scp import SCPConfig as cls
    else:
        if options:
            raise ConfigError(f"--method-option: method {method!r} takes no options (only scp, mdp and acp do)")
        return None
    base = getattr(task, method, None)  # the task file's section of that name
    base = base if isinstance(base, cls) else cls()
    return apply_overrides(base, list(options), "--method-option") if options else base


def method_kwargs(setup: TrialSetup) -> dict[str, Any]:
    kw: dict[str, Any] = {}
    if setup.method_name == "scp":
        kw["prior"] = setup.prior
        cfg = setup.method_config
        kw["config"] = cfg if cfg is not None else method_config("scp", (), setup.task)
    if setup.method_name == "mdp" and setup.method_config is not None:
        kw["primitive"] = setup.method_config.primitive
    if setup.method_name == "acp":
        c = setup.method_config
        if c is not None:
            kw.update(tangential_stiffness=c.tangential_stiffness, rotational_stiffness=c.rotational_stiffness,
                      max_offset=c.max_offset)
        acp = getattr(getattr(setup.policy, "cfg", None), "acp", None)
        if acp is not None:
            kw["stiffness_range"] = (float(acp.k_min), float(acp.k_max))
            kw["default_stiffness"] = float(acp.k_max)
    return kw


def run_trial(setup: TrialSetup, *, seed: int = 0, stain_seed: int | None = None, layout: Any = None,
              loop: LoopConfig | None = None, disturbances: Disturbances | None = None, viewer: Any = None,
              extra_meta: dict[str, Any] | None = None) -> tuple[Any, EpisodeResult]:
    """Play one trial; the stain layout is ``layout`` (a list of StainShape) or drawn from ``stain_seed``."""
    from scp_wbc.sim.stains import StainField

    task = setup.task
    if layout is not None:
        stains = StainField(layout, task.surface.size, task.stains.cell_size)
    else:
        rng = np.random.default_rng(seed if stain_seed is None else stain_seed)
        stains = StainField.from_spec(task.stains, task.surface.size, rng)
    method = make_method(setup.method_name, **method_kwargs(setup))
    cl = ClosedLoop(task, setup.robot, method, setup.policy, loop=loop, disturbances=disturbances, viewer=viewer)
    result = cl.run(stains, seed=seed)
    meta = {"checkpoint": str(setup.checkpoint) if setup.checkpoint else None,
            "layout": _layout_json(stains), **(extra_meta or {})}
    return to_run_log(result, meta), result


def _layout_json(stains: Any) -> Any:
    try:
        from scp_wbc.sim.stains import layout_to_json

        return layout_to_json(stains.shapes)
    except Exception:  # noqa: BLE001 - layout is informative only
        return None
