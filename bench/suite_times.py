"""Where the test suite's time goes: wall and CPU per test phase, summed per test folder.

Run pytest with this module as a plugin and a folder for its records, then summarise them::

    SARTRUST_SUITE_TIMES=/tmp/times .venv/bin/python -m pytest -p bench.suite_times -n 2 tests/console
    .venv/bin/python -m bench.suite_times /tmp/times            # per folder
    .venv/bin/python -m bench.suite_times /tmp/times --tests 20  # and the 20 costliest tests

Each phase (setup, call, teardown) records its wall time and the CPU of the pytest process
(its threads included: in-process apps, thread writers) plus that of child processes reaped
during it (servers, writer processes, the browser's driver: counted when they exit, so in the
teardown of the fixture that stops them). A detached daemon (the PostgreSQL cluster's server)
is not a child and is not counted. On a shared machine wall time depends on the load; CPU
time much less so: compare CPU figures, and quote the load (``uptime``) beside wall figures.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ENV = "SARTRUST_SUITE_TIMES"


def _cpu() -> tuple[float, float]:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, kids.ru_utime + kids.ru_stime


class _Recorder:
    def __init__(self, folder: Path) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        self.out = open(folder / f"{worker}-{os.getpid()}.jsonl", "a")  # noqa: SIM115 - session long

    def _phase(self, item: pytest.Item, phase: str) -> Iterator[None]:
        wall, (own, kids) = time.perf_counter(), _cpu()
        try:
            yield
        finally:
            own2, kids2 = _cpu()
            record = {
                "test": item.nodeid,
                "phase": phase,
                "wall": time.perf_counter() - wall,
                "cpu": own2 - own,
                "children": kids2 - kids,
                "load": os.getloadavg()[0],
            }
            self.out.write(json.dumps(record) + "\n")
            self.out.flush()

    @pytest.hookimpl(wrapper=True)
    def pytest_runtest_setup(self, item: pytest.Item) -> Iterator[None]:
        return (yield from self._phase(item, "setup"))

    @pytest.hookimpl(wrapper=True)
    def pytest_runtest_call(self, item: pytest.Item) -> Iterator[None]:
        return (yield from self._phase(item, "call"))

    @pytest.hookimpl(wrapper=True)
    def pytest_runtest_teardown(self, item: pytest.Item) -> Iterator[None]:
        return (yield from self._phase(item, "teardown"))

    @pytest.hookimpl(wrapper=True)
    def pytest_collection(self, session: pytest.Session) -> Iterator[object]:
        wall, (own, kids) = time.perf_counter(), _cpu()
        try:
            return (yield)
        finally:
            own2, kids2 = _cpu()
            self.out.write(json.dumps({
                "test": "(collection)", "phase": "collect", "wall": time.perf_counter() - wall,
                "cpu": own2 - own, "children": kids2 - kids, "load": os.getloadavg()[0],
            }) + "\n")  # fmt: skip
            self.out.flush()


def pytest_configure(config: pytest.Config) -> None:
    folder = os.environ.get(ENV)
    if folder:
        config.pluginmanager.register(_Recorder(Path(folder)), "sartrust-suite-times")


def folder_of(nodeid: str) -> str:
    parts = nodeid.split("::")[0].split("/")
    return "/".join(parts[:2]) if len(parts) > 2 else parts[0]


def load(folder: Path) -> list[dict[str, Any]]:
    records = []
    for path in sorted(folder.glob("*.jsonl")):
        records += [json.loads(line) for line in path.read_text().splitlines() if line]
    return records


def summary(records: list[dict[str, Any]], top: int = 0) -> str:
    by_dir: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    tests: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    counted: dict[str, set[str]] = defaultdict(set)
    for r in records:
        d = by_dir[folder_of(r["test"])]
        cpu = r["cpu"] + r["children"]
        d[f"{r['phase']}_wall"] += r["wall"]
        d[f"{r['phase']}_cpu"] += cpu
        d["wall"] += r["wall"]
        d["cpu"] += cpu
        if r["phase"] != "collect":
            counted[folder_of(r["test"])].add(r["test"])
            t = tests[r["test"]]
            t["wall"] += r["wall"]
            t["cpu"] += cpu
            t[f"{r['phase']}_cpu"] += cpu
    lines = [
        f"{'folder':<22}{'tests':>6}{'wall s':>9}{'cpu s':>9}"
        f"{'setup cpu':>11}{'call cpu':>10}{'teardown cpu':>14}"
    ]
    total = defaultdict(float)
    for name in sorted(by_dir, key=lambda n: -by_dir[n]["cpu"]):
        d = by_dir[name]
        n = len(counted[name])
        lines.append(
            f"{name:<22}{n:>6}{d['wall']:>9.1f}{d['cpu']:>9.1f}"
            f"{d['setup_cpu']:>11.1f}{d['call_cpu']:>10.1f}{d['teardown_cpu']:>14.1f}"
        )
        for key in ("wall", "cpu"):
            total[key] += d[key]
        total["tests"] += n
    lines.append(f"{'total':<22}{int(total['tests']):>6}{total['wall']:>9.1f}{total['cpu']:>9.1f}")
    loads = [r["load"] for r in records]
    if loads:
        loads.sort()
        lines.append(
            f"1-minute load during the run: median {loads[len(loads) // 2]:.1f} "
            f"(range {loads[0]:.1f}-{loads[-1]:.1f})"
        )
    if top:
        lines.append("")
        lines.append(f"{'cpu s':>8}{'wall s':>8}{'setup':>7}{'call':>7}{'tdown':>7}  test")
        for name in sorted(tests, key=lambda n: -tests[n]["cpu"])[:top]:
            t = tests[name]
            lines.append(
                f"{t['cpu']:>8.1f}{t['wall']:>8.1f}{t['setup_cpu']:>7.1f}{t['call_cpu']:>7.1f}"
                f"{t['teardown_cpu']:>7.1f}  {name}"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help=f"the records (the {ENV} of the run)")
    parser.add_argument("--tests", type=int, default=0, help="also list the N costliest tests")
    args = parser.parse_args(argv)
    print(summary(load(args.folder), args.tests))


if __name__ == "__main__":
    main()
