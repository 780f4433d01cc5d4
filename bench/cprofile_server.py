"""Run ``python -m app.cli ...`` under cProfile and write the profile when it stops
(``bench/load.py --cprofile``).

    python bench/cprofile_server.py OUT -m app.cli serve ...

uvicorn raises the SIGTERM it caught again once it has shut down, with the handler that was
there before it: this one, which writes the profile before the process exits. The checkout
run is the working directory (a reference's too), not this file's. Times are CPU time of the
thread that runs each function.
"""

from __future__ import annotations

import cProfile
import os
import runpy
import signal
import sys
import time


def main() -> None:
    out, flag, module, *rest = sys.argv[1:]
    if flag != "-m":
        raise SystemExit("usage: cprofile_server.py OUT -m MODULE [ARGS...]")
    sys.argv = [module, *rest]
    sys.path[0] = os.getcwd()
    # the CPU time of the thread that runs (the event loop's, mostly), not the wall clock: on
    # a busy machine a wall-clock profile charges a send with the time the receiver ran
    prof = cProfile.Profile(time.thread_time)
    written = False

    def write(*_: object) -> None:
        nonlocal written
        if not written:
            prof.disable()
            prof.dump_stats(out)
            written = True

    def on_term(*_: object) -> None:
        write()
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, on_term)
    prof.enable()
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    finally:
        write()


if __name__ == "__main__":
    main()
