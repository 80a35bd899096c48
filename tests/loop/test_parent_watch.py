"""exit_with_parent: an evaluation's pool worker does not outlive a killed parent."""

import multiprocessing as mp
import os
import signal
import time

import pytest

from scp_wbc.eval.parent_watch import exit_with_parent


def _worker(parent_pid: int, watch: bool) -> None:
    if watch:
        exit_with_parent(parent_pid, period=0.1)
    time.sleep(30.0)  # a long trial


def _middle(watch: bool, pids) -> None:
    """Stands for ``scp-wbc eval``: starts one worker and waits on it."""
    ctx = mp.get_context("spawn")
    w = ctx.Process(target=_worker, args=(os.getpid(), watch))
    w.start()
    pids.put(w.pid)
    w.join()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie still answers kill(0): it is gone for our purpose
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _orphan_after(watch: bool, wait: float) -> tuple[int, bool]:
    ctx = mp.get_context("spawn")
    pids = ctx.Queue()
    middle = ctx.Process(target=_middle, args=(watch, pids))
    middle.start()
    worker = pids.get(timeout=60.0)
    time.sleep(0.5)  # the worker's watch is running
    os.kill(middle.pid, signal.SIGKILL)
    middle.join()
    deadline = time.monotonic() + wait
    while time.monotonic() < deadline and _alive(worker):
        time.sleep(0.05)
    return worker, _alive(worker)


def test_a_worker_ends_with_its_killed_parent():
    worker, alive = _orphan_after(watch=True, wait=10.0)
    assert not alive, f"worker {worker} outlived its parent"


def test_without_the_watch_the_worker_is_orphaned():
    worker, alive = _orphan_after(watch=False, wait=1.0)
    try:
        assert alive  # what the watch is for
    finally:
        if _alive(worker):
            os.kill(worker, signal.SIGKILL)


def test_period_is_checked():
    with pytest.raises(ValueError, match="period"):
        exit_with_parent(os.getppid(), period=0.0)
