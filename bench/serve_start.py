"""Benchmark: how soon `bash scripts/serve.sh` is serving once the machine is set up.

Runs `scripts/serve.sh --port P --db <temporary SQLite>` several times (after one run that may
install) and measures, from the command's start, the seconds until `GET /api/health` answers
200; then stops the server. For reference, in the same run: the time of `sartrust serve` started
directly (no setup script) and of a bare `python -c pass` of the same interpreter, so a loaded
machine can be told apart from a slow script. Medians with min-max over the repeats.

    .venv/bin/python bench/serve_start.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def time_to_serving(command: list[str], port: int, timeout: float = 120.0) -> float:
    started = time.perf_counter()
    process = subprocess.Popen(
        command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        start_new_session=True,
    )  # fmt: skip
    try:
        while time.perf_counter() - started < timeout:
            if process.poll() is not None:
                raise RuntimeError(process.stderr.read().decode()[-2000:])
            try:
                if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=0.5).status_code == 200:
                    return time.perf_counter() - started
            except httpx.HTTPError:
                pass
            time.sleep(0.05)
        raise RuntimeError("not serving within the timeout")
    finally:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


def summary(values: list[float]) -> str:
    return (
        f"median {statistics.median(values):.2f} s (min {min(values):.2f}, max {max(values):.2f})"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    python = str(REPO / ".venv" / "bin" / "python")
    with tempfile.TemporaryDirectory() as tmp:

        def serve_sh() -> tuple[list[str], int]:
            port = free_port()
            db = f"sqlite:///{Path(tmp) / f'serve{port}.sqlite'}"
            return ["bash", "scripts/serve.sh", "--port", str(port), "--db", db], port

        command, port = serve_sh()
        first = time_to_serving(command, port, timeout=900)
        print(f"first run (may install): {first:.2f} s")
        script, direct, bare = [], [], []
        for _ in range(args.repeats):
            command, port = serve_sh()
            script.append(time_to_serving(command, port))
            port = free_port()
            db = f"sqlite:///{Path(tmp) / f'direct{port}.sqlite'}"
            direct.append(time_to_serving(
                [python, "-m", "app.cli", "serve", "--port", str(port), "--db", db], port
            ))  # fmt: skip
            t = time.perf_counter()
            subprocess.run([python, "-c", "pass"], check=True)
            bare.append(time.perf_counter() - t)
    print(f"bash scripts/serve.sh, set up:      {summary(script)}")
    print(f"reference: sartrust serve directly: {summary(direct)}")
    print(f"reference: python -c pass:          {summary(bare)}")
    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (cpus: {os.cpu_count()})")


if __name__ == "__main__":
    sys.exit(main())
