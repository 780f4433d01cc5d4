"""Benchmark: from asking for a replay to its first frame, for a 300 s game (the goal: < 1 s).

A synthetic participant's study is simulated once (`sartrust simulate`: 14 buildings, 12 to
14 injured victims, the gas exploding only just before the 300 s limit, so that the longest
game runs to the limit, 3000 ticks), then a real server (`sartrust serve`) is started on it and
logged in to. Each repeat asks for the replay of the longest game as the viewer does: its first
piece, `GET /console/api/trials/{token}/replay?from=0&to=100` (the server reads the log,
replays and checks ticks 1 to 100, builds their frames, gzips them), timed until the answer is
received and decoded, when the viewer draws its first frame; then the rest in pieces of 1000
ticks (each replays and checks from tick 1 again), timed until the last is decoded (the whole
game scrubbable, every tick checked); and the whole replay in one answer. The first request
after the start is reported apart (it may start the compute process the replay runs in; the
replay page starts that while it loads). For reference, in the same run and the same way:
`GET /console/api/trials/{token}`, the trial's record (the same rows read, nothing replayed),
and the ratio of the first piece to it.
With `--browser`, also Debian's chromium opening the replay page, until its first frame is
drawn (the page's own `data-first-frame-ms`, from its script's start, and the wall time from
navigation). Medians with [min, max] over the repeats; the load (`uptime`) before and after.

    .venv/bin/python bench/replay.py [--repeats 7] [--browser]
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import orjson

REPO = Path(__file__).resolve().parents[1]
SARTRUST = [sys.executable, "-m", "app.cli"]
EMAIL, PASSWORD = "bench@lab.example", "a benchmark password"
PROTOCOL = """\
name: replaybench
practice: {min_trials: 1, max_trials: 1}
main: {trials_per_condition: 2}
game: {time_limit: 300, explosion_time_min: 299, explosion_time_max: 299.9, n_buildings: 14,
       injured_min: 12, injured_max: 14, fires_min: 6, fires_max: 7}
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()


def run(cmd: list[str], stdin: str | None = None) -> str:
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, input=stdin, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{done.stderr[-3000:]}")
    return done.stdout


def longest_trial(db: Path) -> tuple[str, int]:
    import sqlite3

    with sqlite3.connect(db) as con:
        token, tick = con.execute(
            "select token, tick from trials where status = 'ended' order by tick desc limit 1"
        ).fetchone()
    return str(token), int(tick)


def start(url: str, port: int, log: Path) -> subprocess.Popen[bytes]:
    process = subprocess.Popen(
        [*SARTRUST, "serve", "--port", str(port), "--db", url, "--log-level", "warning"],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=log.open("w"), start_new_session=True,
    )  # fmt: skip
    started = time.perf_counter()
    while time.perf_counter() - started < 120:
        if process.poll() is not None:
            raise SystemExit(f"the server stopped:\n{log.read_text()[-3000:]}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=0.5).status_code == 200:
                return process
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    raise SystemExit("the server did not start within 120 s")


def stop(process: subprocess.Popen[bytes]) -> None:
    os.killpg(process.pid, signal.SIGTERM)
    try:
        process.wait(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()


def login(base: str) -> httpx.Client:
    client = httpx.Client(base_url=base, timeout=60)
    page = client.get("/login")
    csrf = re.search(r'name="csrf_token" value="([^"]+)"', page.text)
    assert csrf, "no CSRF token on the login page"
    response = client.post(
        "/login", data={"email": EMAIL, "password": PASSWORD, "csrf_token": csrf.group(1)}
    )
    if response.status_code not in (200, 303):
        raise SystemExit(f"login failed: {response.status_code}")
    return client


def timed_get(client: httpx.Client, path: str) -> tuple[float, dict, int]:
    started = time.perf_counter()
    response = client.get(path, headers={"Accept-Encoding": "gzip"})
    response.raise_for_status()
    data = orjson.loads(response.content)
    return time.perf_counter() - started, data, len(response.content)


def summary(xs: list[float]) -> str:
    return f"{statistics.median(xs) * 1000:.0f} ms [{min(xs) * 1000:.0f}, {max(xs) * 1000:.0f}]"


def browser_runs(
    base: str, token: str, repeats: int
) -> tuple[list[float], list[float], list[float]]:
    from playwright.sync_api import sync_playwright

    chromium = os.environ.get("SARTRUST_CHROMIUM") or "/usr/bin/chromium"
    walls, own, reference = [], [], []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=["--headless", "--no-sandbox"])
        context = browser.new_context()
        page = context.new_page()
        page.goto(base + "/login")
        page.fill("input[name=email]", EMAIL)
        page.fill("input[name=password]", PASSWORD)
        page.click("button[type=submit]")
        page.wait_for_url("**/console")
        for _ in range(repeats):
            started = time.perf_counter()
            page.goto(f"{base}/console/trials/{token}")
            page.wait_for_selector("body[data-windows]", timeout=60_000)
            reference.append(time.perf_counter() - started)
            started = time.perf_counter()
            page.goto(f"{base}/console/trials/{token}/replay")
            page.wait_for_selector("[data-replay][data-ready=true]", timeout=60_000)
            walls.append(time.perf_counter() - started)
            own.append(float(page.get_attribute("[data-replay]", "data-first-frame-ms")) / 1000)
            # the next page only once this one has every piece (one compute process serves all)
            page.wait_for_selector("[data-replay][data-loaded=true]", timeout=120_000)
        browser.close()
    return walls, own, reference


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--browser", action="store_true", help="also time the page in chromium")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "study.sqlite"
        url = f"sqlite:///{db}"
        protocol = Path(tmp) / "replaybench.yaml"
        protocol.write_text(PROTOCOL)
        print("simulating one participant's study (300 s games) ...", flush=True)
        run([*SARTRUST, "simulate", "--participants", "1", "--seed", str(args.seed),
             "--protocol", str(protocol), "--db", url, "--quiet"])  # fmt: skip
        run([*SARTRUST, "admin", "--db", url, "add", EMAIL, "--password-stdin"], PASSWORD + "\n")
        token, ticks = longest_trial(db)
        port = free_port()
        server = start(url, port, Path(tmp) / "server.log")
        try:
            base = f"http://127.0.0.1:{port}"
            client = login(base)
            load_before = uptime()
            path = f"/console/api/trials/{token}/replay"
            cold, data, size = timed_get(client, path)
            if not data["check"]["ok"]:
                raise SystemExit(f"the replay does not match its log: {data['check']['message']}")
            replay, pieces, whole, record = [], [], [], []
            for n in range(args.repeats):
                w, _, _ = timed_get(client, f"/console/api/trials/{token}")
                record.append(w)
                started = time.perf_counter()
                w, piece, _ = timed_get(client, f"{path}?from=0&to=100")
                replay.append(w)
                while not piece["done"]:
                    at = piece["to"]
                    _, piece, _ = timed_get(client, f"{path}?from={at}&to={at + 1000}")
                pieces.append(time.perf_counter() - started)
                assert piece["check"]["ok"] and piece["check"]["ticks"] == ticks
                w, data, size = timed_get(client, path)
                whole.append(w)
                print(f"repeat {n + 1}: first piece {replay[-1] * 1000:.0f} ms, every piece "
                      f"{pieces[-1] * 1000:.0f} ms, whole {w * 1000:.0f} ms, record "
                      f"{record[-1] * 1000:.0f} ms", flush=True)  # fmt: skip
            walls = own = reference = None
            if args.browser:
                walls, own, reference = browser_runs(base, token, args.repeats)
            load_after = uptime()
        finally:
            stop(server)
    ratio = [r / q for r, q in zip(replay, record, strict=True)]
    print()
    print(f"game: {ticks} ticks ({ticks / 10:.0f} s of game time at 10 ticks/s), every tick "
          f"checked: {data['check']['ticks']}; the whole answer {size / 1e3:.0f} kB of JSON")  # fmt: skip
    print(f"uptime before: {load_before}")
    print(f"uptime after:  {load_after}")
    print(f"first request after the start (compute process cold): {cold * 1000:.0f} ms")
    print(f"first piece (ticks 0-100), request to decoded (first frame): {summary(replay)} "
          f"over {args.repeats}")  # fmt: skip
    print(f"every piece, as the page asks for them (all frames, all checked): {summary(pieces)}")
    print(f"the whole replay in one answer:                    {summary(whole)}")
    print(f"reference, the trial's record (no replay):         {summary(record)}")
    print(f"ratio first piece / record: {statistics.median(ratio):.1f} [{min(ratio):.1f}, "
          f"{max(ratio):.1f}]")  # fmt: skip
    if walls is not None and own is not None and reference is not None:
        print(f"browser, navigation to first frame drawn:         {summary(walls)}")
        print(f"browser, the page's script start to first frame:  {summary(own)}")
        print(f"browser reference, the trial's page to its first update: {summary(reference)}")
    goal = statistics.median(replay) < 1.0
    print(f"goal (< 1 s to the first frame): {'met' if goal else 'NOT met'} by the median")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
