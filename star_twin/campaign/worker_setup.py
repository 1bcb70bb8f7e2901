"""Dask worker preload: a worker process ignores SIGINT.

A Ctrl-C to the terminal's process group reaches every process of a campaign. The
campaign's own process handles it (it stops its workers and writes what finished);
a worker that raised ``KeyboardInterrupt`` inside its event loop would only print
tracebacks. Loaded by name (``preload=[__name__]``) in each worker of the local cluster.
"""
from __future__ import annotations

import signal
import threading


def ignore_sigint() -> None:
    """SIGINT ignored in this process (only from the main thread, where handlers are set)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def dask_setup(worker) -> None:  # noqa: ARG001 - Dask's preload hook
    """Dask calls this in the worker process as the worker starts."""
    ignore_sigint()


ignore_sigint()
