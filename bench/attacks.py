"""Attacks on a running server while a bystander trial plays (``bench/fuzz.py --attacks``).

- **login flood**: ``--flood`` concurrent wrong logins for one account from one address, in
  waves, for ``--seconds``;
- **alias bomb**: a 1.8 kB protocol of nested YAML aliases (9^9 values) uploaded by a logged-in
  experimenter, over and over;
- **XFF rotation**: wrong logins, each claiming another ``X-Forwarded-For`` (and another
  account, so that only the address's limit applies).

First a reference with no attack; during it and each attack, a bystander demo trial sends an input every 0.1 s and times each ack (send to ack,
at the client); each attack prints the bystander's ack p50/p99/max (goal: p99 < 50 ms), the
answers by status, and for the XFF rotation how many addresses the server believed (the login
throttle's keys).
"""

from __future__ import annotations

import asyncio
import re
import time
from collections import Counter
from typing import Any

import httpx

GOAL_ACK_P99_MS = 50.0
CSRF = re.compile(r'name="csrf_token" value="([^"]+)"')
BYSTANDER_INPUTS = [
    {"kind": "inquire", "robot": "R1"},
    {"kind": "inquire", "robot": "R2"},
]


def alias_bomb(levels: int = 9) -> str:
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    return "name: bomb\n" + "\n".join(lines) + "\n"


def _pct(values: list[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


async def bystander(base: str, stop: asyncio.Event) -> list[float]:
    """A demo trial's ack times (ms) until ``stop``."""
    from app.live.client import TrialClient
    from tests.live.server_process import demo_trial

    token = await asyncio.to_thread(demo_trial, base, 11)
    client = await TrialClient.connect(base.replace("http", "ws", 1) + f"/ws/trial/{token}")
    times: list[float] = []
    try:
        i = 0
        while not stop.is_set():
            started = time.perf_counter()
            await client.act(BYSTANDER_INPUTS[i % len(BYSTANDER_INPUTS)], timeout=30)
            times.append((time.perf_counter() - started) * 1000)
            i += 1
            await asyncio.sleep(0.1)
    finally:
        await client.close()
    return times


async def _csrf(http: httpx.AsyncClient, path: str, headers: dict[str, str] | None = None) -> str:
    page = await http.get(path, headers=headers)
    found = CSRF.search(page.text)
    if found is None:
        raise RuntimeError(f"no CSRF token on {path} ({page.status_code})")
    return found.group(1)


async def login_flood(base: str, email: str, flood: int, seconds: float) -> Counter[int]:
    codes: Counter[int] = Counter()
    async with httpx.AsyncClient(base_url=base, timeout=60) as http:
        token = await _csrf(http, "/login")
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            answers = await asyncio.gather(
                *(
                    http.post("/login", data={"email": email, "password": "wrong password!",
                                              "csrf_token": token})
                    for _ in range(flood)
                ),
                return_exceptions=True,
            )  # fmt: skip
            for a in answers:
                codes[a.status_code if isinstance(a, httpx.Response) else 0] += 1
    return codes


async def bomb_uploads(base: str, email: str, password: str, seconds: float) -> Counter[int]:
    codes: Counter[int] = Counter()
    async with httpx.AsyncClient(base_url=base, timeout=120) as http:
        token = await _csrf(http, "/login")
        await http.post("/login", data={"email": email, "password": password, "csrf_token": token})
        deadline = time.monotonic() + seconds
        text = alias_bomb().encode()
        while time.monotonic() < deadline:
            csrf = await _csrf(http, "/console")
            r = await http.post(
                "/console/studies",
                data={"csrf_token": csrf},
                files={"protocol_file": ("bomb.yaml", text, "text/yaml")},
            )
            codes[r.status_code] += 1
    return codes


async def xff_rotation(base: str, n: int) -> Counter[int]:
    codes: Counter[int] = Counter()
    async with httpx.AsyncClient(base_url=base, timeout=60) as http:
        for i in range(n):
            xff = {"X-Forwarded-For": f"198.51.{i // 250}.{i % 250 + 1}"}
            token = await _csrf(http, "/login", xff)
            r = await http.post(
                "/login",
                data={"email": f"u{i}@lab.example", "password": "wrong password!",
                      "csrf_token": token},
                headers=xff,
            )  # fmt: skip
            codes[r.status_code] += 1
    return codes


def believed_addresses(db_url: str) -> int:
    from sqlalchemy import create_engine, text

    engine = create_engine(db_url)
    try:
        with engine.connect() as conn:
            return int(
                conn.execute(
                    text("select count(*) from login_throttle where key like 'address:%'")
                ).scalar()
                or 0
            )
    finally:
        engine.dispose()


ATTACKS = {"login flood": login_flood, "alias bomb": bomb_uploads, "XFF rotation": xff_rotation}


def _attack_in_child(name: str, args: tuple[Any, ...]) -> Counter[int]:
    return asyncio.run(ATTACKS[name](*args))


async def _during(base: str, attack: Any) -> tuple[Any, list[float]]:
    """The bystander's ack times while ``attack`` runs: a coroutine, or ``(name, args)`` of
    one of :data:`ATTACKS`, run in a child process of its own so that the attacker's client
    work (40 answers parsed at once) never delays the bystander's client: the times are the
    server's."""
    stop = asyncio.Event()
    watcher = asyncio.create_task(bystander(base, stop))
    await asyncio.sleep(1.0)  # the bystander's game runs before the attack starts
    try:
        if isinstance(attack, tuple):
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(1, mp_context=context) as child:
                result = await asyncio.get_running_loop().run_in_executor(
                    child, _attack_in_child, *attack
                )
        else:
            result = await attack
    finally:
        stop.set()
    return result, await watcher


def run_attacks(
    base: str, db_url: str, *, email: str, password: str, flood: int = 40, seconds: float = 10.0
) -> list[str]:
    """Every attack in turn with the bystander; the printed lines."""
    lines: list[str] = []

    async def main() -> None:
        # the bomb first: the flood then locks this address out of the account's login
        async def idle() -> Counter[int]:
            await asyncio.sleep(seconds)
            return Counter()

        for name, attack in (
            ("no attack (reference)", idle()),
            ("alias bomb", ("alias bomb", (base, email, password, seconds))),
            ("login flood", ("login flood", (base, email, flood, seconds))),
            ("XFF rotation", ("XFF rotation", (base, 60))),
        ):
            codes, acks = await _during(base, attack)
            p50, p99 = _pct(acks, 0.5), _pct(acks, 0.99)
            verdict = "meets" if p99 is not None and p99 < GOAL_ACK_P99_MS else "misses"
            shown = ", ".join(f"{k}: {v}" for k, v in sorted(codes.items()))
            lines.append(
                f"{name}: answers {{{shown}}}; bystander acks {len(acks)}, p50 "
                f"{p50:.1f} ms, p99 {p99:.1f} ms, max {max(acks):.1f} ms ({verdict} the "
                f"{GOAL_ACK_P99_MS:.0f} ms goal)"
                if acks
                else f"{name}: answers {{{shown}}}; no bystander ack"
            )
        lines.append(
            f"XFF rotation: addresses the server believed: {believed_addresses(db_url)} "
            "(1: the connection's own)"
        )

    asyncio.run(main())
    return lines


__all__ = ["GOAL_ACK_P99_MS", "alias_bomb", "run_attacks"]
