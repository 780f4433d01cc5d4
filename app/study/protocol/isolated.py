"""Checking an uploaded protocol in a process of its own, with a time limit.

The bounded loader (``loader.py``) keeps a check small, but a check is still pure-Python YAML
and Pydantic work of up to 256 kB: it must not run in the thread that writes every trial and
consent, nor on the event loop. :func:`check_isolated` runs :func:`parse_protocol` in a fresh
child process under a CPU-time and memory limit, and waits for it in the calling thread (the web
layer calls it from a worker thread). The children are forked by multiprocessing's fork server:
a single-threaded process started once (no fork of the threaded server) that has imported this
module and the loader, so a check starts in milliseconds instead of importing them again (about
0.7 s of CPU, seconds on a busy machine); each check is still a process of its own, forked from
the same untouched state. The child says when it is ready, so the time limit counts the check
only, not the start of the fork server. A child over its time is killed and the file is refused.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.connection
import resource
from collections.abc import Callable
from typing import Any

from app.study.protocol.loader import ProtocolError, parse_protocol
from app.study.protocol.model import Protocol

#: seconds a check may take once its process runs (a 256 kB protocol takes well under one)
CHECK_SECONDS = 10.0
#: seconds the child may take to start and import (a loaded machine is slow at this)
START_SECONDS = 120.0
#: the child's address space (a bound on what one file can make it allocate)
MEMORY_BYTES = 2 * 1024**3


class IsolatedTimeout(RuntimeError):
    """The child did not answer within its time (it was killed)."""


class IsolatedFailure(RuntimeError):
    """The child died without an answer (out of memory, killed)."""


def _child(
    conn: multiprocessing.connection.Connection,
    fn: Callable[..., Any],
    args: tuple[Any, ...],
    cpu_seconds: int,
    memory: int,
) -> None:
    with contextlib.suppress(ValueError, OSError):  # limits the system refuses stay unset
        resource.setrlimit(resource.RLIMIT_CPU, (cpu_seconds, cpu_seconds + 1))
        resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
    conn.send(("ready",))
    try:
        result: tuple[Any, ...] = ("ok", fn(*args))
    except BaseException as exc:
        result = ("raised", exc)
    conn.send(result)
    conn.close()


def run_isolated(
    fn: Callable[..., Any],
    *args: Any,
    timeout: float = CHECK_SECONDS,
    start_timeout: float = START_SECONDS,
    memory: int = MEMORY_BYTES,
) -> Any:
    """``fn(*args)`` in a fresh child process; its result, or what it raised. Raises
    :class:`IsolatedTimeout` when it runs longer than ``timeout`` seconds (then it is killed),
    :class:`IsolatedFailure` when it dies without an answer. ``fn`` must be importable."""
    ctx = multiprocessing.get_context("forkserver")
    # what the fork server imports once, before its first fork (no effect once it runs)
    ctx.set_forkserver_preload([__name__])
    ours, theirs = ctx.Pipe(duplex=False)
    cpu = int(timeout) + 2  # the kernel's own stop, should this process die meanwhile
    proc = ctx.Process(
        target=_child,
        args=(theirs, fn, args, cpu, memory),
        name="sartrust-protocol-check",
        daemon=True,
    )
    proc.start()
    theirs.close()
    try:
        try:
            if not ours.poll(start_timeout):
                raise IsolatedTimeout(f"the check did not start within {start_timeout:g} s")
            ours.recv()  # ready
            if not ours.poll(timeout):
                raise IsolatedTimeout(f"the check took longer than {timeout:g} s")
            kind, value = ours.recv()
        except (EOFError, OSError):
            raise IsolatedFailure("the check stopped without an answer") from None
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join(10)
        ours.close()
    if kind == "raised":
        raise value
    return value


def check_isolated(text: str, source: str, *, timeout: float = CHECK_SECONDS) -> Protocol:
    """:func:`parse_protocol` of ``text`` in its own process; ProtocolError when it is refused,
    takes longer than ``timeout`` or makes the check fail."""
    try:
        protocol: Protocol = run_isolated(parse_protocol, text, source, timeout=timeout)
    except IsolatedTimeout:
        raise ProtocolError(
            source, 1, f"checking it took longer than {timeout:g} s: make it smaller or simpler"
        ) from None
    except (IsolatedFailure, MemoryError):
        raise ProtocolError(
            source, 1, "checking it ran out of memory: make it smaller or simpler"
        ) from None
    return protocol


__all__ = ["CHECK_SECONDS", "IsolatedFailure", "IsolatedTimeout", "check_isolated", "run_isolated"]
