"""SIGKILL soak: bots play a study while the server is killed at random moments and restarted.

    python -m bench.soak --kills 50                  # the server process SIGKILLed 50 times
    python -m bench.soak --kills 20 --kill writer    # the writer process alone, 20 times
    python -m bench.soak --kills 10 --restart-policy replace
    python -m bench.soak --db postgresql --kills 10  # a throwaway PostgreSQL cluster
    python -m bench.soak --db postgresql --workers 2 --kills 50  # two workers (shared hosting)

A real ``sartrust serve`` on a short study protocol (1-2 practice games, 1 trial per condition,
40 s games at ``--time-scale``); ``--bots`` participants at a time walk the study pages and play
every game over real websockets, and go on through every kill as a person would: a page that
does not load is asked for again, a dropped game socket reconnects (re-sending the inputs not yet
acked), and new participants start as others finish, until the kills are done. Between kills
the bench waits until the bots play again (an ack arrives), then a random ``--min-gap``..
``--max-gap`` seconds. ``--kill server`` SIGKILLs
the server and its child processes (no shutdown handler runs) and starts a new server on the same
database and port; ``--kill writer`` SIGKILLs only the writer process (the server stays up and
resumes the stopped trials itself). With ``--workers N`` (PostgreSQL) the server is
``sartrust serve --workers N``: a supervisor and N workers under shared hosting on ports PORT..
PORT+N-1; the bots are spread over the workers (pages and sockets each to its own), and a kill
SIGKILLs the supervisor, every worker and their children at once.

Prints: kills, acks the bots received and how many of them the database holds with the same tick
and answer (the rest are lost: the goal is 0), trials resumed and replaced after the kills,
participants' flow positions checked after each kill (a page confirmed before a kill is never
taken back) and those kept, participants finished, 5xx answers seen, and the machine's load.
Exit status 1 when an ack or a flow position was lost.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import html
import os
import platform
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from app.bots.participant import _ACTION, _ATTR, BotParticipant, TrialRecord, _ignore_refusal
from app.live.client import resolve_ws_url

REPO = Path(__file__).resolve().parents[1]

PROTOCOL = """\
name: soak
practice: {min_trials: 1, max_trials: 2}
main: {trials_per_condition: 1}
game: {time_limit: 40, explosion_time_min: 24, explosion_time_max: 36}
"""

#: one address sends everything here: the per-address limits would refuse most of it
UNLIMITED = {
    "SARTRUST_LIMITS__PAGES": "100000/minute",
    "SARTRUST_LIMITS__STUDY_ENTRIES": "100000/minute",
    "SARTRUST_LIMITS__WEBSOCKET_CONNECTS": "100000/minute",
    "SARTRUST_LIMITS__TRIAL_CONNECTS": "100000/minute",
    "SARTRUST_LIMITS__MESSAGES": "100000/second",
    "PYTHONWARNINGS": "ignore",
}

_POSITION = re.compile(r"^/p/([^/]+)/(\d+)/")


@dataclass
class Tally:
    acks: list[tuple[str, int, int, bool]] = field(default_factory=list)  # token, seq, tick, ok
    positions_checked: int = 0
    positions_kept: int = 0
    position_losses: list[str] = field(default_factory=list)
    finished: int = 0
    server_errors: list[str] = field(default_factory=list)
    kills: int = 0
    #: bumped at every kill: a bot checks its position once per kill
    epoch: int = 0
    #: acks received so far (all bots): the killer waits for play between kills
    acks_received: int = 0


class Server:
    """``sartrust serve`` on a fixed port, killed and restarted on the same database."""

    def __init__(
        self, db_url: str, protocol: Path, port: int, log: Path, args: list[str], workers: int = 1
    ) -> None:
        self.db_url, self.protocol, self.port, self.log_path = db_url, protocol, port, log
        self.url = f"http://127.0.0.1:{port}"
        #: every worker's address (one without --workers)
        self.urls = [f"http://127.0.0.1:{port + i}" for i in range(workers)]
        self.args = args + (["--workers", str(workers)] if workers > 1 else [])
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, timeout: float = 120.0) -> None:
        cmd = [
            sys.executable, "-m", "app.cli", "serve", "--port", str(self.port), "--db",
            self.db_url, "--protocol", str(self.protocol), "--log-level", "warning", *self.args,
        ]  # fmt: skip
        with open(self.log_path, "ab") as log:
            self.proc = subprocess.Popen(
                cmd, cwd=REPO, stdout=log, stderr=log, env={**os.environ, **UNLIMITED}
            )
        deadline = time.monotonic() + timeout
        waiting = list(self.urls)
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"the server exited; see {self.log_path}")
            try:
                if httpx.get(f"{waiting[0]}/api/health", timeout=1.0).status_code == 200:
                    waiting.pop(0)
                    if not waiting:
                        return
                    continue
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise TimeoutError(f"the server did not start; see {self.log_path}")

    def children(self) -> list[Any]:
        import psutil

        assert self.proc is not None
        try:
            return psutil.Process(self.proc.pid).children(recursive=True)
        except psutil.NoSuchProcess:
            return []

    def kill(self) -> None:
        """SIGKILL the server, then the children it leaves behind (writer, model fits)."""
        assert self.proc is not None
        children = self.children()
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(30)
        for child in children:
            try:
                child.kill()
                child.wait(10)
            except Exception:
                pass

    def writer(self) -> Any:
        """The live writer process (the child holding the database file open, or the first
        spawned child when it is PostgreSQL), or None."""
        import psutil

        children = [c for c in self.children() if _alive(c, psutil)]
        name = self.db_url.rsplit("/", 1)[-1]
        writer = [c for c in children if any(f.path.endswith(name) for f in _files(c))]
        if not writer and children and not self.db_url.startswith("sqlite"):
            writer = [min(children, key=lambda c: c.create_time())]
        return writer[0] if writer else None

    def kill_writer(self, timeout: float = 120.0) -> int:
        """SIGKILL the writer process alone, once a live one is there; its pid."""
        deadline = time.monotonic() + timeout
        while (writer := self.writer()) is None:
            if time.monotonic() > deadline:
                raise RuntimeError("no writer process found")
            time.sleep(0.1)
        writer.kill()  # a zombie until the server notices and reaps it (writer() skips zombies)
        return int(writer.pid)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            children = self.children()
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
            for child in children:
                with contextlib.suppress(Exception):
                    child.kill()


def _alive(proc: Any, psutil: Any) -> bool:
    try:
        return bool(proc.status() != psutil.STATUS_ZOMBIE)
    except psutil.Error:
        return False


def _files(proc: Any) -> list[Any]:
    try:
        return list(proc.open_files())
    except Exception:
        return []


class SoakBot(BotParticipant):
    """A participant who carries on through server kills (retries pages, reconnects games)."""

    tally: Tally
    stop_at: float = 0.0

    async def soak(self, tally: Tally) -> None:
        self.tally = tally
        self._confirmed = 0  # the highest page position the server has confirmed
        self._epoch = tally.epoch
        pid = f"soak{self.seed}x{self.index}"
        async with httpx.AsyncClient(base_url=self.server, timeout=30.0) as http:
            self.http = http
            r = await self._get(self.link, params={"PROLIFIC_PID": pid, "STUDY_ID": "soak"})
            deadline = time.monotonic() + self.timeout
            while time.monotonic() < deadline:
                r = await self._check_position(r)
                attrs = dict(_ATTR.findall(r.text))
                path = r.url.path
                if self.code is None and path.startswith("/p/"):
                    self.code = path.split("/")[2]
                if "trial-token" in attrs:
                    token = attrs["trial-token"]
                    if token not in self._played:
                        page = path.rstrip("/").split("/")[-1]
                        ws_url = resolve_ws_url(html.unescape(attrs["ws-url"]), self.server)
                        await self._soak_play(ws_url, token, page)
                        self._played.add(token)
                    else:
                        await asyncio.sleep(0.1)
                    r = await self._get(html.unescape(attrs.get("next-url", f"/p/{self.code}")))
                    continue
                kind = attrs.get("page-kind")
                if kind == "debrief":
                    self.tally.finished += 1
                    return
                action = _ACTION.search(r.text)
                if kind is None or action is None:  # a message page (e.g. busy): ask again
                    await asyncio.sleep(0.5)
                    r = await self._get(f"/p/{self.code}" if self.code else self.link)
                    continue
                if kind == "admission":  # the device check (a laptop, its round trip)
                    form = await self._device(http)
                else:
                    form = self._answer(kind, r.text, path.rstrip("/").split("/")[-1])
                r = await self._send("POST", html.unescape(action.group(1)), data=form)
                if r.status_code == 409 and self.code:  # sent twice across a kill: resync
                    r = await self._get(f"/p/{self.code}")

    async def _check_position(self, r: httpx.Response) -> httpx.Response:
        """Once per kill: the page the server now shows is not before the one confirmed."""
        m = _POSITION.match(r.url.path)
        if m is None:
            return r
        position = int(m.group(2))
        if self.tally.epoch != self._epoch:
            self._epoch = self.tally.epoch
            self.tally.positions_checked += 1
            if position >= self._confirmed:
                self.tally.positions_kept += 1
            else:
                self.tally.position_losses.append(
                    f"{self.code}: page {position} after a kill, {self._confirmed} confirmed"
                )
        self._confirmed = max(self._confirmed, position)
        return r

    async def _get(self, url: str, **kw: Any) -> httpx.Response:
        return await self._send("GET", url, **kw)

    async def _send(self, method: str, url: str, **kw: Any) -> httpx.Response:
        """The request until the server answers it (down: wait; 429/503: wait as told)."""
        while True:
            try:
                r = await self.http.request(method, url, follow_redirects=True, **kw)
            except httpx.TransportError:
                await asyncio.sleep(0.3)
                continue
            if r.status_code >= 500 and r.status_code != 503:
                self.tally.server_errors.append(f"{r.status_code} {method} {url}")
            if r.status_code in (429, 503) or r.status_code >= 500:
                await asyncio.sleep(min(5.0, float(r.headers.get("retry-after", "1") or 1)))
                if r.history:  # it went through; the page after it was refused
                    method, url, kw = "GET", str(r.url), {}
                continue
            return r

    def _count_ack(self, message: dict[str, Any]) -> None:
        if message.get("type") == "ack":
            self.tally.acks_received += 1

    async def _soak_play(self, ws_url: str, token: str, page: str) -> None:
        from app.game.scripted_human import ScriptedHuman
        from app.live.client import TrialClient

        client = TrialClient(ws_url)
        client.on_message = lambda m: self._count_ack(m)
        await client.reconnect_until_back(timeout=180, max_wait=1.0)
        human = ScriptedHuman(int(self.rng.integers(2**31)), trust={"R1": 0.3, "R2": 0.7})
        last = -1
        try:
            while client.ended is None:
                if client.closed.is_set():
                    await client.reconnect_until_back(timeout=180, max_wait=1.0)
                    continue
                if client.tick != last and client.status == "running":
                    last = client.tick
                    for inp in human.decide(client.view):
                        try:
                            _ignore_refusal(client, await client.send_input(inp))
                        except Exception:  # the socket dropped mid-send: reconnect re-sends
                            break
                with contextlib.suppress(ConnectionError, TimeoutError):
                    await client.wait_for(
                        lambda c, t=last: c.tick != t or c.ended is not None, timeout=30
                    )
        finally:
            await client.close()
            for seq, ack in client.acks.items():
                self.tally.acks.append((token, seq, int(ack["tick"]), bool(ack["accepted"])))
        phase = "practice" if page.startswith("practice") else "main"
        self.trials.append(TrialRecord(phase, page, token, None, 0, 0, 0, 0.0))


def acks_found(db_url: str, acks: list[tuple[str, int, int, bool]]) -> tuple[int, list[str]]:
    """How many acks the database holds as sent (same seq, tick and answer), following each
    trial's replacements; the missing ones."""
    from sqlalchemy import create_engine, text

    engine = create_engine(db_url)
    stored: dict[str, dict[int, tuple[int, bool]]] = {}
    try:
        with engine.connect() as conn:
            tokens = {t for t, *_ in acks}
            chain_of: dict[str, list[int]] = {}
            for token in tokens:
                row = conn.execute(
                    text("select id, replaced_by_id from trials where token = :t"), {"t": token}
                ).first()
                ids = []
                while row is not None:
                    ids.append(row[0])
                    if row[1] is None:
                        break
                    row = conn.execute(
                        text("select id, replaced_by_id from trials where id = :i"), {"i": row[1]}
                    ).first()
                chain_of[token] = ids
            for token, ids in chain_of.items():
                got: dict[int, tuple[int, bool]] = {}
                for tid in ids:
                    for seq, tick, accepted in conn.execute(
                        text("select seq, tick, accepted from trial_inputs "
                             "where trial_id = :i and seq is not null"), {"i": tid},
                    ):  # fmt: skip
                        got.setdefault(int(seq), (int(tick), bool(accepted)))
                stored[token] = got
    finally:
        engine.dispose()
    missing = [
        f"{token} seq {seq}: acked at tick {tick} ({ok}), stored {stored[token].get(seq)}"
        for token, seq, tick, ok in acks
        if stored[token].get(seq) != (tick, ok)
    ]
    return len(acks) - len(missing), missing


def restart_counts(db_url: str) -> dict[str, int]:
    from sqlalchemy import create_engine, text

    engine = create_engine(db_url)
    try:
        with engine.connect() as conn:
            one = lambda q: int(conn.execute(text(q)).scalar() or 0)  # noqa: E731
            return {
                "resumed": one(
                    "select count(*) from trial_transitions where reason in ('server restart', "
                    "'resumed after a storage failure') and to_status in ('paused', 'running')"
                ),
                "replaced": one("select count(*) from trials where replaces_id is not null"),
                "invalid after a kill": one(
                    "select count(*) from trial_transitions where to_status = 'invalid' and "
                    "(reason like 'server restart%' or reason like 'resumed after%')"
                ),
                "trials": one("select count(*) from trials"),
            }
    finally:
        engine.dispose()


async def soak(args: argparse.Namespace, server: Server, tally: Tally) -> None:
    rng = random.Random(args.seed)
    done = asyncio.Event()

    async def bots() -> None:
        index = 0
        running: set[asyncio.Task[None]] = set()
        while not done.is_set() or running:
            while not done.is_set() and len(running) < args.bots:
                url = server.urls[index % len(server.urls)]
                bot = SoakBot(url, seed=args.seed, index=index, timeout=args.bot_timeout)
                index += 1
                task = asyncio.create_task(bot.soak(tally))
                running.add(task)
                task.add_done_callback(running.discard)
            await asyncio.sleep(0.2)

    async def killer() -> None:
        try:
            for i in range(args.kills):
                # play between kills: the bots are back (a new ack), then a random while
                seen, deadline = tally.acks_received, time.monotonic() + 120
                while tally.acks_received <= seen and time.monotonic() < deadline:
                    await asyncio.sleep(0.1)
                await asyncio.sleep(rng.uniform(args.min_gap, args.max_gap))
                if args.kill == "writer":
                    pid = await asyncio.to_thread(server.kill_writer)
                    tally.epoch += 1
                    note = f"writer {pid}"
                else:
                    server.kill()
                    tally.epoch += 1
                    await asyncio.to_thread(server.start)
                    note = "server"
                tally.kills += 1
                print(f"kill {i + 1}/{args.kills} ({note}); acks so far {len(tally.acks)}, "
                      f"finished {tally.finished}", flush=True)  # fmt: skip
        finally:
            done.set()

    await asyncio.gather(bots(), killer())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--kills", type=int, default=50)
    parser.add_argument("--kill", choices=("server", "writer"), default="server")
    parser.add_argument("--bots", type=int, default=4, help="participants playing at a time")
    parser.add_argument("--min-gap", type=float, default=1.0, help="s of play between kills")
    parser.add_argument("--max-gap", type=float, default=5.0)
    parser.add_argument("--time-scale", type=float, default=10.0)
    parser.add_argument("--restart-policy", choices=("resume", "replace"), default="resume")
    parser.add_argument("--db", default=None, help="database URL, or 'postgresql' (throwaway)")
    parser.add_argument("--port", type=int, default=8322)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--bot-timeout", type=float, default=900.0)
    parser.add_argument(
        "--workers", type=int, default=1, help="worker processes (shared hosting; PostgreSQL)"
    )
    args = parser.parse_args(argv)
    if args.workers > 1 and (args.db is None or args.db.startswith("sqlite")):
        parser.error("--workers needs PostgreSQL (--db postgresql or a postgresql URL)")
    if args.workers > 1 and args.kill == "writer":
        parser.error("--kill writer goes with one worker")

    tmp = Path(tempfile.mkdtemp(prefix="sartrust-soak-"))
    protocol = tmp / "soak.yaml"
    protocol.write_text(PROTOCOL)
    cluster = None
    db_url = args.db or f"sqlite:///{tmp / 'soak.sqlite'}"
    if args.db == "postgresql":
        sys.path.insert(0, str(REPO))
        from tests.pg import Cluster

        cluster = Cluster().start()
        db_url = cluster.new_database()
    load_before = os.getloadavg()
    print(f"bench/soak: {platform.node()}, {os.cpu_count()} cores, load {load_before}; "
          f"db {db_url.split('@')[-1]}; kill {args.kill} x{args.kills}; {args.bots} bots; "
          f"time scale {args.time_scale}; policy {args.restart_policy}; "
          f"workers {args.workers}", flush=True)  # fmt: skip
    server = Server(db_url, protocol, args.port, tmp / "server.log",
                    ["--time-scale", str(args.time_scale), "--restart-policy",
                     args.restart_policy], workers=args.workers)  # fmt: skip
    tally = Tally()
    started = time.monotonic()
    try:
        server.start()
        asyncio.run(soak(args, server, tally))
    except BaseException:
        server.stop()
        if cluster is not None:  # the throwaway cluster goes with a failed run too
            cluster.stop()
        raise
    server.stop()
    wall = time.monotonic() - started
    try:
        found, missing = acks_found(db_url, tally.acks)
        counts = restart_counts(db_url)
    finally:
        if cluster is not None:
            cluster.stop()
    print(f"kills {tally.kills} ({args.kill}, {args.workers} worker(s)), wall {wall:.0f} s")
    print(f"acks sent {len(tally.acks)}, acks found {found}, lost {len(missing)}")
    print(f"trials {counts['trials']}: resumed {counts['resumed']}, replaced {counts['replaced']}, "
          f"made invalid by a kill {counts['invalid after a kill']}")  # fmt: skip
    print(
        f"flow positions checked after a kill {tally.positions_checked}, kept "
        f"{tally.positions_kept}, lost {len(tally.position_losses)}"
    )
    print(f"participants finished {tally.finished}; 5xx answers {len(tally.server_errors)}")
    print(f"load average before {load_before}, after {os.getloadavg()}; log {tmp}/server.log")
    for line in (missing + tally.position_losses + tally.server_errors)[:30]:
        print("  " + line)
    return 1 if (missing or tally.position_losses) else 0


if __name__ == "__main__":
    sys.exit(main())
