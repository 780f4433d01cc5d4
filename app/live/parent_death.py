"""Child processes of the server that must not outlive it (the model-fit worker).

A SIGKILLed server runs no shutdown code, and a process pool's worker never notices: it holds
both ends of its own call queue, so it waits on it forever. The writer process needs nothing of
this: the end of its socket is its signal to stop (after committing what it has read).
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_WATCH_SECONDS = 1.0


def die_with_parent(parent_pid: int) -> None:
    """Process-pool initializer: end this process when ``parent_pid`` (its parent) ends.

    On Linux the kernel sends SIGKILL at the parent's death (``prctl(PR_SET_PDEATHSIG)``):
    nothing to poll, and it works while a fit holds the GIL, which a watchdog thread could not.
    The signal follows the *thread* that started this process: the server's pool starts its
    worker from the event loop's thread, which lives as long as the server. Elsewhere a daemon
    thread compares the parent's pid every second.
    """
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            errno = ctypes.get_errno()
            raise OSError(errno, f"prctl(PR_SET_PDEATHSIG): {os.strerror(errno)}")
    else:
        threading.Thread(
            target=_watch, args=(parent_pid,), name="sartrust-parent", daemon=True
        ).start()
    if os.getppid() != parent_pid:  # the parent died before the death signal was set
        os._exit(1)


def _watch(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        threading.Event().wait(_WATCH_SECONDS)
    os._exit(1)
