"""Start-up of a sweep's local worker processes: light enough to run before any heavy import.

A spawned worker runs :func:`worker_init` as soon as it has unpickled it, before the first run
imports MuJoCo, CasADi or SciPy. So this module imports nothing beyond the standard library:
a sweep killed one second after its start (SIGKILL, which it cannot pass on) leaves no worker
behind, even one still loading its modules on a busy machine.
"""

from __future__ import annotations

import os
import signal

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
ORPHAN_CHECK_S = 0.2  # where the kernel cannot signal a parent's death: how often to look

_STARTED = None  # a worker's view of the pool pass's started flags, one byte a run


def worker_init(started_flags, sweep_pid: int) -> None:
    """Pool worker start-up: mark started runs in ``started_flags`` (a shared byte array, one
    a run of the pool pass: a flag, unlike a queue, never fills, so no worker ever waits for
    the sweep to read it); leave Ctrl-C to the sweep's own process; die with the sweep
    (:func:`die_with_parent`)."""
    global _STARTED
    _STARTED = started_flags
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(sweep_pid)


def report_start_then(task, config_dict: dict, index: int) -> dict:
    """Mark run ``index`` of the pool pass started, then run ``task(config_dict)``."""
    _STARTED[index] = 1
    return task(config_dict)


def die_with_parent(parent: int) -> None:
    """End this process as soon as process ``parent`` is gone.

    On Linux the kernel does it: ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` asks for SIGKILL when the
    parent dies, then a look at the parent catches a parent that died before that call.
    ``parent`` is passed in, not read here: the sweep may have died while this process
    started, and then the parent is already PID 1 or a subreaper. Elsewhere a daemon thread
    looks every :data:`ORPHAN_CHECK_S` seconds.
    """
    if _kernel_signals_parent_death():
        if os.getppid() != parent:
            os._exit(1)
        return
    import threading
    import time

    def watch():
        while os.getppid() == parent:
            time.sleep(ORPHAN_CHECK_S)
        os._exit(1)

    threading.Thread(target=watch, name="exit-when-orphaned", daemon=True).start()


def _kernel_signals_parent_death() -> bool:
    """Ask the kernel for SIGKILL at the parent's death; False where it cannot."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False
