"""CPU per tick message through a real uvicorn websocket: the direct frame write against ASGI.

Serves ``--connections`` websockets from uvicorn in this process with the server's protocol
(:class:`app.live.rooms.wire.FrameProtocol`, permessage-deflate off), each wrapped in the live
server's :class:`Connection`; a client process (on ``--client-cpus``) opens them and reads and
drops every frame. Then, in rounds that alternate the two paths, every connection is sent one
message per "tick" (``--ticks`` ticks a round, 10 ms apart): through the scope's
``sartrust.write_text`` (one frame written straight to the transport), or with it turned off,
through starlette's ``send_text`` and uvicorn's ASGI send as before. The event loop thread's
CPU time (``time.thread_time``) around each tick's sends, per message: median and range over
the rounds and the ratio by pair. The kernel's write (and loopback delivery) is in both.

    .venv/bin/python bench/frame_send.py --connections 1000 --rounds 9 --server-cpus 0 --client-cpus 1
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import uvicorn  # noqa: E402
from starlette.applications import Starlette  # noqa: E402
from starlette.routing import WebSocketRoute  # noqa: E402
from starlette.websockets import WebSocket  # noqa: E402

from app.live.metrics import LiveMetrics  # noqa: E402
from app.live.rooms.connection import Connection  # noqa: E402
from app.live.rooms.wire import FrameProtocol  # noqa: E402

#: about a tick message's size (a patch of the moving agents and the clock)
TEXT = (
    '{"v":1,"type":"tick","tick":1234,"time":123.4,"patch":{"tick":1234,"time_left":476.6,'
    '"agents":{"robot-1":{"x":12.345,"y":6.789,"status":"moving"},"robot-2":{"x":3.21,'
    '"y":9.876,"status":"working","progress":0.4567}},"activities":{"a3":{"progress":0.123,'
    '"remaining":12.3}},"gas":{"density":0.0312}}}'
)

CLIENT = r"""
import asyncio, sys
from websockets.asyncio.client import connect
async def one(url, ready):
    async with connect(url, max_size=None, compression=None) as ws:
        ready.append(1)
        async for _ in ws:
            pass
async def main(url, n):
    ready = []
    tasks = [asyncio.create_task(one(url, ready)) for _ in range(n)]
    await asyncio.gather(*tasks, return_exceptions=True)
asyncio.run(main(sys.argv[1], int(sys.argv[2])))
"""


def pin(cpus: str | None) -> None:
    if cpus:
        os.sched_setaffinity(0, {int(c) for c in cpus.split(",")})


async def run(args: argparse.Namespace) -> None:
    conns: list[Connection] = []

    async def socket(websocket: WebSocket) -> None:
        await websocket.accept()
        conn = Connection(websocket, LiveMetrics())
        sender = asyncio.create_task(conn.run_sender())
        conns.append(conn)
        try:
            while (await websocket.receive())["type"] != "websocket.disconnect":
                pass
        finally:
            conn.close()
            await sender

    app = Starlette(routes=[WebSocketRoute("/ws", socket)])
    config = uvicorn.Config(
        app,
        host="127.0.0.1",
        port=args.port,
        ws=FrameProtocol,
        ws_per_message_deflate=False,
        log_level="warning",
        lifespan="off",
    )
    server = uvicorn.Server(config)
    serving = asyncio.create_task(server.serve())
    while not server.started:
        await asyncio.sleep(0.05)
    client_cmd = [
        sys.executable,
        "-c",
        CLIENT,
        f"ws://127.0.0.1:{args.port}/ws",
        str(args.connections),
    ]
    client = subprocess.Popen(
        client_cmd,
        preexec_fn=(lambda: pin(args.client_cpus)) if args.client_cpus else None,
    )
    deadline = time.monotonic() + 120
    while len(conns) < args.connections and time.monotonic() < deadline:
        await asyncio.sleep(0.1)
    if len(conns) < args.connections:
        raise SystemExit(f"only {len(conns)} connections")
    direct = [c._write_text for c in conns]
    if any(w is None for w in direct):
        raise SystemExit("the protocol gave no write_text")

    async def one_round(use_direct: bool) -> float:
        for conn, w in zip(conns, direct, strict=True):
            conn._write_text = w if use_direct else None
        cpu = 0.0
        sent = 0
        for _ in range(args.ticks):
            t0 = time.thread_time()
            for conn in conns:
                conn.send(TEXT)
            cpu += time.thread_time() - t0
            sent += len(conns)
            await asyncio.sleep(0.01)
        await asyncio.sleep(0.1)
        return cpu / sent * 1e6

    await one_round(True)  # warm-up
    await one_round(False)
    a: list[float] = []
    b: list[float] = []
    for _ in range(args.rounds):
        a.append(await one_round(True))
        b.append(await one_round(False))
    ratios = [x / y for x, y in zip(a, b, strict=True)]
    suspended = sum(c.metrics.suspended_writes for c in conns)

    def line(name: str, xs: list[float]) -> str:
        return f"{name:<16} {statistics.median(xs):6.2f} µs CPU per message ({min(xs):.2f}-{max(xs):.2f})"

    print(
        f"{args.connections} connections, {args.rounds} rounds of {args.ticks} ticks, "
        f"load average {os.getloadavg()[0]:.1f}, {len(TEXT)}-byte messages, "
        f"suspended writes {suspended}"
    )
    print(line("direct frame", a))
    print(line("ASGI send_text", b))
    print(
        f"ratio direct / ASGI by pair: {statistics.median(ratios):.2f} "
        f"({min(ratios):.2f}-{max(ratios):.2f})"
    )
    for conn in conns:
        conn.close()
    client.terminate()
    client.wait()
    server.should_exit = True
    await serving


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--connections", type=int, default=500)
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--ticks", type=int, default=20)
    parser.add_argument("--port", type=int, default=50931)
    parser.add_argument("--server-cpus", default=None)
    parser.add_argument("--client-cpus", default=None)
    args = parser.parse_args()
    pin(args.server_cpus)
    try:
        import uvloop

        uvloop.install()
    except ImportError:  # pragma: no cover
        pass
    asyncio.run(run(args))


if __name__ == "__main__":
    main()
