"""Demonstration datasets: scripted-operator episodes written to the zarr replay buffer.

Episode ``k`` of a dataset created with seed ``S`` uses the episode seed
``episode_seed(S, attempt)``; attempts that fail are skipped unless ``keep_failed``. Writes are
per episode and atomic (see :mod:`scp_wbc.data.replay_buffer`), so a dataset interrupted at any
point reopens with its complete episodes and a second call with the same arguments resumes
where it stopped.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, NamedTuple

import numpy as np

from scp_wbc.config import ConfigError
from scp_wbc.data.replay_buffer import ReplayBuffer, SchemaMismatchError, demos_schema
from scp_wbc.expert.episode import (EpisodeConfig, EpisodeResult, ExpertMethod, prepare_robot_and_plant, run_episode,
                                    start_configuration)
from scp_wbc.expert.operator import OperatorConfig
from scp_wbc.expert.start import StartSpread, draw_start, start_task


log = logging.getLogger(__name__)


class DemosError(ConfigError):
    """Bad arguments for demonstration generation."""


def episode_seed(seed: int, attempt: int) -> int:
    """Seed of the ``attempt``-th episode of a dataset created with ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(attempt)]).generate_state(1)[0])


@dataclass
class DemosReport:
    """What a :func:`generate_demos` call did."""

    path: Path
    episodes: int
    written: int
    attempts: int
    failed: int
    seconds: float


def dataset_attrs(task: Any, robot: Any, seed: int, controller_options: list[str] | None = None,
                  stain_options: list[str] | None = None, start_spread: StartSpread | None = None) -> dict[str, Any]:
    """Root attributes of a demonstration dataset (compared when a dataset is resumed).
    ``controller_options``: the ``KEY=VALUE`` changes already applied to ``task.controller``
    (a dataset recorded before the key has none stored, and is not checked for it), on the
    controller defaults of revision ``controller_defaults``
    (:data:`~scp_wbc.control.config.CONTROLLER_DEFAULTS`; see :func:`resumable_attrs`).
    ``stain_options`` (those applied to ``task.stains``) and ``start_spread`` are stored only when
    given (a dataset without them used the task's stains and its approach pose)."""
    from scp_wbc.control.config import CONTROLLER_DEFAULTS

    extra: dict[str, Any] = {}
    if stain_options:
        extra["stain_options"] = list(stain_options)
    if start_spread is not None and start_spread.active:
        extra["start_spread"] = start_spread.to_json()
    return {**extra, "task": task.name, "robot": robot.name, "camera_names": list(task.cameras.names),
            "image_size": list(task.cameras.size), "camera_fovy_deg": float(task.cameras.fovy_deg),
            "camera_framing": float(task.cameras.framing), "low_dim_hz": float(task.episode.record_hz),
            "image_hz": float(task.episode.policy_hz), "seed": int(seed), "generator": "scripted-operator",
            "controller_options": list(controller_options or []), "controller_defaults": CONTROLLER_DEFAULTS}


def resumable_attrs(out: str | Path, attrs: dict[str, Any]) -> dict[str, Any]:
    """``attrs`` as the dataset at ``out`` stores them when it was recorded under the same controller
    on an earlier revision of the controller defaults; otherwise ``attrs`` unchanged (a new dataset,
    or one :meth:`ReplayBuffer.open_or_create` compares).

    A dataset that stores ``controller_options`` was recorded under the revision it stores as
    ``controller_defaults`` (1 when it stores none): it is the same controller when the options asked
    for now are its own plus those that restore that revision's defaults
    (:func:`~scp_wbc.control.config.defaults_options`), in any order.

    Raises:
        SchemaMismatchError: a dataset of an earlier revision asked to go on under another controller.
    """
    from scp_wbc.control.config import CONTROLLER_DEFAULTS, defaults_options

    path = Path(out)
    if not (path.exists() and any(path.iterdir())):
        return attrs
    try:
        stored = ReplayBuffer.open(path, "r").attrs
    except (ValueError, OSError, KeyError):  # not a dataset: the resume check reports it
        return attrs
    if "controller_options" not in stored:
        return attrs
    revision = stored.get("controller_defaults", 1)
    if not isinstance(revision, int) or revision >= CONTROLLER_DEFAULTS:
        return attrs
    old = list(stored["controller_options"])
    restore = defaults_options(revision)
    if sorted(old + restore) != sorted(attrs["controller_options"]):
        raise SchemaMismatchError(
            f"{path}: recorded under revision {revision} of the controller defaults with controller options "
            f"{old}; it goes on only with the same controller: --controller-option "
            f"{' --controller-option '.join(old + restore)}")
    same = {k: v for k, v in attrs.items() if k != "controller_defaults"}
    same["controller_options"] = old
    if "controller_defaults" in stored:
        same["controller_defaults"] = revision
    return same


def generate_demos(task: Any, robot: Any, episodes: int, seed: int, out: str | Path, *,
                   keep_failed: bool = False, max_attempts: int | None = None,
                   episode_config: EpisodeConfig | None = None, operator_config: OperatorConfig | None = None,
                   progress: Callable[[int, int], None] | None = None,
                   on_episode: Callable[[dict[str, Any]], None] | None = None,
                   controller_options: list[str] | None = None, workers: int = 1,
                   stain_options: list[str] | None = None, start_spread: StartSpread | None = None) -> DemosReport:
    """Write ``episodes`` scripted demonstrations of ``task`` with ``robot`` to the buffer at ``out``.

    Args:
        task: TaskConfig; robot: RobotModel.
        episodes: total number of episodes the dataset should hold (>= 1); existing ones count.
        seed: dataset seed (stored; resuming with another seed is an error).
        out: dataset directory (created, or resumed if it holds a dataset of the same schema).
        keep_failed: also store unsuccessful episodes (their ``success`` is False).
        max_attempts: attempts allowed in total (default ``2 * episodes + 10``).
        episode_config: runner settings (images are always on).
        progress: called with (episodes in the dataset, target) after each write.
        on_episode: called with each episode's metadata.
        controller_options: the ``KEY=VALUE`` changes applied to ``task.controller`` (recorded in
            the dataset's attributes; the caller applies them).
        workers: processes that run attempts at once (>= 1). The attempts are still written in
            order, by this process, so the dataset is the one a single process writes, bit for
            bit; attempts run ahead of the last one needed are dropped.
        stain_options: the ``KEY=VALUE`` changes applied to ``task.stains`` (recorded; the caller
            applies them).
        start_spread: start a share of the episodes above a drawn point (recorded, and each
            episode's start in its metadata); None or inactive: all at the approach pose.

    Raises:
        DemosError: ``episodes < 1`` or ``workers < 1``; SchemaMismatchError: ``out`` holds
        another schema or attrs, or episodes recorded before the dataset stored what it now asks
        for (stain options, a start spread).
    """
    import time

    if not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise DemosError(f"--episodes must be a positive integer, got {episodes!r}")
    if not isinstance(workers, (int, np.integer)) or workers < 1:
        raise DemosError(f"--workers must be a positive integer, got {workers!r}")
    t0 = time.perf_counter()
    cfg = episode_config or EpisodeConfig()
    cfg.images = True
    schema = demos_schema(robot.n, list(task.cameras.names), tuple(task.cameras.size))
    attrs = resumable_attrs(out, dataset_attrs(task, robot, seed, controller_options, stain_options, start_spread))
    rb = ReplayBuffer.open_or_create(out, attrs, schema)
    for key in ("stain_options", "start_spread"):  # stored only when given: compare their absence too
        if (key in attrs) != (key in rb.attrs):
            raise SchemaMismatchError(f"{out}: its episodes were recorded {'without' if key in attrs else 'with'} "
                                      f"{key} {rb.attrs.get(key, '')}; record these into another --out")
    spread = start_spread if start_spread is not None and start_spread.active else None
    have = rb.n_episodes
    metas = rb.attrs["episodes"]
    first = (max(int(m.get("attempt", -1)) for m in metas) + 1) if metas else 0
    limit = first + (max_attempts if max_attempts is not None else 2 * (episodes - have) + 10)
    written = failed = attempts = 0
    if rb.n_episodes < episodes:
        setup = _Setup(task, robot, seed, cfg, operator_config, spread)
        results = (_parallel_attempts(setup, first, limit, int(workers)) if workers > 1
                   else _serial_attempts(setup, first, limit))
        try:
            for res in results:
                attempts += 1
                meta = res.meta
                if not meta["success"]:
                    failed += 1
                    if not keep_failed:
                        continue
                rb.append_episode(res.low_dim, res.images, res.obs_time, res.obs_index, meta)
                written += 1
                if on_episode is not None:
                    on_episode(meta)
                if progress is not None:
                    progress(rb.n_episodes, episodes)
                if rb.n_episodes >= episodes:
                    break
        finally:
            results.close()  # ends the workers, or closes the plant
    return DemosReport(Path(out), rb.n_episodes, written, attempts, failed, time.perf_counter() - t0)


class _Setup(NamedTuple):
    """What every attempt of one dataset shares (pickled to each worker)."""

    task: Any
    robot: Any
    seed: int
    config: EpisodeConfig
    operator: OperatorConfig | None
    start: StartSpread | None = None


def _run_attempt(plant: Any, q0: np.ndarray, setup: _Setup, attempt: int) -> EpisodeResult:
    """One attempt from ``q0`` (the approach configuration), or from the start its seed draws
    when the dataset spreads its starts (``start`` in the metadata: local x, y and height, m;
    an unreachable draw starts at ``q0`` and records None)."""
    seed = episode_seed(setup.seed, attempt)
    start = draw_start(setup.start, setup.task, seed) if setup.start is not None else None
    if start is not None:
        from scp_wbc.robot.ik import IKError

        try:
            q0 = start_configuration(setup.robot, start_task(setup.task, start))
        except IKError as exc:
            log.warning("attempt %d starts at the approach pose: the drawn start is out of reach (%s)", attempt, exc)
            start = None
    res = run_episode(setup.task, setup.robot, ExpertMethod(setup.operator), seed=seed, config=setup.config,
                      plant=plant, q0=q0)
    res.meta = dict(res.meta, attempt=attempt)
    if setup.start is not None:
        res.meta["start"] = None if start is None else [round(v, 6) for v in start]
    return res


def _serial_attempts(setup: _Setup, first: int, limit: int) -> Iterator[EpisodeResult]:
    """Attempts ``first, first + 1, ...`` (< ``limit``) in this process, on one plant."""
    plant = prepare_robot_and_plant(setup.robot, setup.task, setup.seed)
    try:
        q0 = start_configuration(setup.robot, setup.task)
        for attempt in range(first, limit):
            yield _run_attempt(plant, q0, setup, attempt)
    finally:
        plant.close()


def _worker_main(setup: _Setup, tasks: Any, results: Any, parent_pid: int) -> None:
    """A recording process: runs the attempts it is handed until it gets None, and puts
    ``(attempt, result, error)`` on ``results`` (the traceback's text where the attempt raised)."""
    import os
    import traceback

    from scp_wbc.eval.parent_watch import exit_with_parent

    exit_with_parent(parent_pid)
    os.environ.setdefault("MUJOCO_GL", "egl")
    plant = prepare_robot_and_plant(setup.robot, setup.task, setup.seed)
    q0 = start_configuration(setup.robot, setup.task)
    try:
        while (attempt := tasks.get()) is not None:
            try:
                results.put((attempt, _run_attempt(plant, q0, setup, attempt), None))
            except Exception:  # noqa: BLE001 - handed to the writer, which raises it
                results.put((attempt, None, traceback.format_exc()))
    finally:
        plant.close()


def _parallel_attempts(setup: _Setup, first: int, limit: int, workers: int) -> Iterator[EpisodeResult]:
    """The attempts of :func:`_serial_attempts`, in the same order, run by ``workers`` spawned
    processes with at most ``workers`` attempts ahead of the one the writer waits for. The
    processes are ended when the writer stops (attempts run ahead are dropped).

    Raises:
        DemosError: an attempt raised in a worker, or a worker ended on its own.
    """
    import multiprocessing as mp
    import os
    import queue

    ctx = mp.get_context("spawn")
    tasks, results = ctx.Queue(), ctx.Queue()
    procs = [ctx.Process(target=_worker_main, args=(setup, tasks, results, os.getpid()), daemon=True,
                         name=f"demos-worker-{i}") for i in range(workers)]
    for p in procs:
        p.start()
    done: dict[int, EpisodeResult] = {}
    nxt = first
    try:
        for attempt in range(first, limit):
            while nxt < limit and nxt < attempt + workers + 1:
                tasks.put(nxt)
                nxt += 1
            while attempt not in done:
                try:
                    a, res, error = results.get(timeout=1.0)
                except queue.Empty:
                    dead = [p for p in procs if p.exitcode is not None]
                    if dead:
                        raise DemosError(f"demonstration worker {dead[0].name} ended with exit code "
                                         f"{dead[0].exitcode} before attempt {attempt} came back") from None
                    continue
                if error is not None:
                    raise DemosError(f"attempt {a} failed in a demonstration worker:\n{error}")
                done[a] = res
            yield done.pop(attempt)
    finally:
        for p in procs:
            if p.exitcode is None:
                p.terminate()
        for p in procs:
            p.join(10.0)
            if p.exitcode is None:
                p.kill()
                p.join()
        for q in (tasks, results):
            q.cancel_join_thread()  # what is left in them was for the workers just ended
            q.close()
