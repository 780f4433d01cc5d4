"""The server's own work per refused login, against its work per liveness check in the same run.

    python -m bench.login_refusals [--n 300] [--repeat 5]

The app runs in this process (its lifespan, a SQLite file, one experimenter account); requests
go through its whole middleware stack by httpx's ASGI transport, one at a time, so the time per
request is the event loop's work for it (plus the client's, the same for both kinds). After 8
wrong passwords the account is refused from this address, so each further wrong login is
answered 429 from the refusal cache: no database and no password check, only the form, the
CSRF check and the page. Prints the median and range over ``--repeat`` runs of ``--n``
requests of each kind, the ratio of the medians, and the machine's load. ``--checkout DIR``
measures the code of another checkout (a reference), with this one's bench.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path

CSRF = re.compile(r'name="csrf_token" value="([^"]+)"')
EMAIL, PASSWORD = "bench@lab.example", "a bench password 1234"


async def measure(n: int, repeat: int) -> dict[str, list[float]]:
    import httpx

    from app.console import accounts
    from app.data.db import make_engine, session_factory, upgrade
    from app.live.settings import LiveSettings
    from app.web.config import Settings
    from app.web.main import create_app

    url = f"sqlite:///{Path(tempfile.mkdtemp(prefix='sartrust-refusals-')) / 'db.sqlite'}"
    upgrade(url)
    engine = make_engine(url)
    with session_factory(engine).begin() as s:
        accounts.add_account(s, email=EMAIL, password=PASSWORD)
    engine.dispose()
    app = create_app(Settings(database_url=url, live=LiveSettings(writer="thread")))
    out: dict[str, list[float]] = {"refused login": [], "liveness check": []}
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app, client=("192.0.2.7", 40000))
        async with httpx.AsyncClient(transport=transport, base_url="http://bench") as http:
            page = await http.get("/login")
            found = CSRF.search(page.text)
            assert found, "no CSRF token on the login page"
            form = {"email": EMAIL, "password": "wrong password!", "csrf_token": found.group(1)}
            for _ in range(8):
                answer = await http.post("/login", data=form)
            assert answer.status_code == 429, answer.status_code
            for _ in range(repeat):
                for kind, call in (
                    ("refused login", lambda: http.post("/login", data=form)),
                    ("liveness check", lambda: http.get("/api/health")),
                ):
                    started = time.perf_counter()
                    for _ in range(n):
                        answer = await call()
                    out[kind].append((time.perf_counter() - started) / n * 1000)
                    assert answer.status_code in (200, 429), answer.status_code
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=300, help="requests of each kind per run")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--checkout", type=Path, default=None, help="measure this checkout's app")
    args = parser.parse_args(argv)
    if args.checkout is not None:
        sys.path.insert(0, str(args.checkout.resolve()))
    import app

    load = os.getloadavg()
    got = asyncio.run(measure(args.n, args.repeat))
    print(f"bench/login_refusals: code {Path(app.__file__).parent.parent}, {os.cpu_count()} "
          f"cores, load {load[0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the end")  # fmt: skip
    medians = {}
    for kind, values in got.items():
        medians[kind] = statistics.median(values)
        print(f"{kind}: {medians[kind]:.2f} ms per request (median of {len(values)} runs of "
              f"{args.n}; range {min(values):.2f}-{max(values):.2f})")  # fmt: skip
    print(f"ratio refused login / liveness check: "
          f"{medians['refused login'] / medians['liveness check']:.2f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
