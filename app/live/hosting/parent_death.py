"""Child processes of the server that must not outlive it: the model-fit worker, and the
workers of ``sartrust serve --workers N``.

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


def set_death_signal(signum: int) -> bool:
    """Have the kernel send ``signum`` to this process when its parent dies (Linux's
    ``prctl(PR_SET_PDEATHSIG)``); False where there is no such thing.

    The signal follows the *thread* that started this process: a server starts its children
    from the event loop's thread and the supervisor from its only one, which live as long as
    the process does."""
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, signum, 0, 0, 0) != 0:
        errno = ctypes.get_errno()
        raise OSError(errno, f"prctl(PR_SET_PDEATHSIG): {os.strerror(errno)}")
    return True


def die_with_parent(parent_pid: int) -> None:
    """Process-pool initializer: end this process when ``parent_pid`` (its parent) ends.

    On Linux the kernel kills it at the parent's death (:func:`set_death_signal`): nothing to
    poll, and it works while a fit holds the GIL, which a watchdog thread could not. Elsewhere
    a daemon thread compares the parent's pid every second.
    """
    if not set_death_signal(signal.SIGKILL):
        threading.Thread(
            target=_watch, args=(parent_pid,), name="sartrust-parent", daemon=True
        ).start()
    if os.getppid() != parent_pid:  # the parent died before the death signal was set
        os._exit(1)


def fit_worker_start(parent_pid: int) -> None:
    """Initializer of the server's fit worker: it dies with the server, and ignores Ctrl-C and
    SIGTERM, which a terminal or systemd sends to the whole process group: the server stops it
    once its requests are answered, so a fit under way when the server is told to stop still
    ends and its participant's page is saved."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    die_with_parent(parent_pid)


def stop_with_parent(parent_pid: int) -> None:
    """``preexec_fn`` of a supervised worker server: SIGTERM (a clean stop: it writes what it
    has and hands its trials over) when the supervisor dies, however it dies (Linux only)."""
    if set_death_signal(signal.SIGTERM) and os.getppid() != parent_pid:
        os.kill(os.getpid(), signal.SIGTERM)


def _watch(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        threading.Event().wait(_WATCH_SECONDS)
    os._exit(1)
