"""A worker process that ends when the process that started it is gone.

A pool worker of ``scp-wbc eval`` outlives its parent when the parent is killed (SIGTERM,
SIGKILL, the machine's job control): it keeps simulating a trial whose result nobody will
read, on cores the next run needs. :func:`exit_with_parent` starts a daemon thread that polls
the parent's pid and ends the worker once the worker has been re-parented.
"""

from __future__ import annotations

import logging
import os
import threading
import time

log = logging.getLogger(__name__)


def exit_with_parent(parent_pid: int, period: float = 0.5, code: int = 1) -> threading.Thread:
    """Start a daemon thread that ends this process (``os._exit(code)``) within ``period`` s
    (wall clock) of ``os.getppid()`` no longer being ``parent_pid``; returns the thread.

    ``os._exit`` skips the worker's cleanup on purpose: a worker writes nothing itself (its
    parent appends the trial records), so there is nothing to flush, and a half-torn-down
    interpreter is what must not linger."""
    if period <= 0.0:
        raise ValueError(f"period must be > 0 s, got {period}")

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(period)
        log.warning("parent process %d is gone: worker %d exits", parent_pid, os.getpid())
        os._exit(code)

    thread = threading.Thread(target=watch, name=f"exit-with-{parent_pid}", daemon=True)
    thread.start()
    return thread
