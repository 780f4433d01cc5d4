"""CPU per message of a connection's two write paths, in one process (noise-robust ratio).

A tick message to an idle connection is written at once from the tick (``Connection.send``);
before, every message went through the connection's outbox and woke its sender task (still the
path while a write is suspended). Both run here over starlette's real ``WebSocket`` on an ASGI
``send`` that only counts, alternating in rounds, and the CPU time per message of each (median
and range over the rounds) and their ratio are printed: the part of a room-tick that the
sender-task wake-up costs. Sockets, the kernel and uvicorn's framing are the same in both and
not in this figure.

    .venv/bin/python bench/send_path.py --connections 1000 --rounds 7
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from starlette.websockets import WebSocket  # noqa: E402

from app.live.metrics import LiveMetrics  # noqa: E402
from app.live.rooms.connection import Connection  # noqa: E402

TEXT = '{"v":1,"type":"tick","tick":12,"time":1.2,"patch":{"tick":12,"time":1.2}}'


async def connections(n: int) -> tuple[list[Connection], list[asyncio.Task], list[int]]:
    count = [0]

    async def receive() -> dict:
        return {"type": "websocket.connect"}

    async def send(message: dict) -> None:
        count[0] += 1

    conns, tasks = [], []
    for _ in range(n):
        ws = WebSocket({"type": "websocket", "path": "/ws", "headers": []}, receive, send)
        await ws.accept()
        conn = Connection(ws, LiveMetrics())
        conns.append(conn)
        tasks.append(asyncio.create_task(conn.run_sender()))
    await asyncio.sleep(0)
    return conns, tasks, count


async def one_round(conns: list[Connection], count: list[int], ticks: int, queued: bool) -> float:
    """CPU µs per message: ``ticks`` times a message to every connection, then the loop runs
    until all are written (as between two clock slots)."""
    want = count[0]
    t0 = time.process_time()
    for _ in range(ticks):
        for conn in conns:
            if queued:  # the outbox and the sender task
                conn._put((TEXT, None, 0.0))
            else:
                conn.send(TEXT)
        want += len(conns)
        while count[0] < want:
            await asyncio.sleep(0)
    return 1e6 * (time.process_time() - t0) / (ticks * len(conns))


async def main_async(n: int, rounds: int, ticks: int) -> dict[str, list[float]]:
    conns, tasks, count = await connections(n)
    out: dict[str, list[float]] = {"at once": [], "sender task": []}
    for r in range(rounds):
        order = [False, True] if r % 2 == 0 else [True, False]
        for queued in order:
            out["sender task" if queued else "at once"].append(
                await one_round(conns, count, ticks, queued)
            )
    for conn in conns:
        conn.close()
    await asyncio.gather(*tasks)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--connections", type=int, default=1000)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--ticks", type=int, default=20, help="messages per connection a round")
    args = parser.parse_args(argv)
    import os

    import uvloop

    load = os.getloadavg()
    out = uvloop.run(main_async(args.connections, args.rounds, args.ticks))
    med = {k: statistics.median(v) for k, v in out.items()}
    print(f"{args.connections} connections, {args.rounds} rounds x {args.ticks} messages each, "
          f"uvloop; load average {load[0]:.1f} at the start")  # fmt: skip
    for k, v in out.items():
        print(f"  {k:<12} {med[k]:6.2f} µs CPU per message ({min(v):.2f}-{max(v):.2f})")
    print(f"  ratio at once / sender task: {med['at once'] / med['sender task']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
