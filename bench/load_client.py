"""The load benchmark's participants: many cheap websocket clients in one process.

``bench/load.py`` starts one or more of these processes, each driving a share of the trials.
A client here is a bare RFC 6455 client on an ``asyncio.Protocol`` (handshake, unmasked server
frames in, masked text frames out, pongs): it does not decode tick messages, it reads their
tick number from the fixed prefix the server writes (``{"v":1,"type":"tick","tick":K,``), and
decodes only acks. So the load it puts on a 2-core machine is small next to the server's, and
its own CPU is measured and reported.

What it measures is what a participant feels, on the client's clock:

- ``ack``: an input sent -> its ack received;
- ``effect``: an input sent -> the first tick message at or after the tick its ack named (the
  first frame showing the input's effect).

Protocol on stdin/stdout (JSON lines): it prints ``{"ready": n}`` once its clients are connected;
then ``measure`` on stdin clears its samples and starts its CPU count, ``stop`` ends the run
and makes it print its samples and CPU, and exit.

    python bench/load_client.py WS_BASE RATE SEED TOKEN [TOKEN ...]
"""

from __future__ import annotations

import asyncio
import base64
import json
import os
import random
import struct
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

TICK_PREFIX = b'{"v":1,"type":"tick","tick":'
ACK_PREFIX = b'{"v":1,"type":"ack",'
_now = time.perf_counter


#: seconds every client has to connect (a busy machine, or clients pinned to one core, is slow)
CONNECT_SECONDS = 600


def random_input(rng: random.Random) -> dict:
    kind = rng.choice(
        ["inquire", "inquire", "instruct", "instruct", "move", "search", "treat", "shut_gas"]
    )
    if kind == "inquire":
        return {"kind": "inquire", "robot": rng.choice(["R1", "R2"])}
    if kind == "instruct":
        return {
            "kind": "instruct",
            "robot": rng.choice(["R1", "R2"]),
            "building": rng.randint(1, 6),
        }
    if kind == "move":
        return {"kind": "move", "target": rng.choice([1, 2, 3, 4, 5, 6, "shelter"])}
    return {"kind": kind}


class Samples:
    def __init__(self) -> None:
        self.ack: list[float] = []
        self.effect: list[float] = []
        self.sent = 0
        self.messages = 0
        self.errors = 0
        self.closed = 0

    def clear(self) -> None:
        self.__init__()  # type: ignore[misc]


class CheapClient(asyncio.Protocol):
    """One participant's socket: a websocket client reduced to what the benchmark needs."""

    def __init__(self, host: str, path: str, samples: Samples) -> None:
        self.host, self.path, self.samples = host, path, samples
        self.transport: asyncio.Transport | None = None
        self.buffer = bytearray()
        self.upgraded = False
        self.ready: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self.sent_at: dict[int, float] = {}
        self.waiting_tick: list[tuple[int, float]] = []  # (tick of the ack, sent at)
        self.next_seq = 1
        self.open = False

    # -- asyncio.Protocol ----------------------------------------------------------------
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]
        key = base64.b64encode(os.urandom(16)).decode()
        self.transport.write(  # type: ignore[union-attr]
            (
                f"GET {self.path} HTTP/1.1\r\nHost: {self.host}\r\nUpgrade: websocket\r\n"
                f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                "Sec-WebSocket-Version: 13\r\n\r\n"
            ).encode()
        )

    def connection_lost(self, exc: Exception | None) -> None:
        self.open = False
        self.samples.closed += 1
        if not self.ready.done():
            self.ready.set_exception(ConnectionError(f"closed before the state ({exc})"))

    def data_received(self, data: bytes) -> None:
        buf = self.buffer
        buf += data
        if not self.upgraded:
            end = buf.find(b"\r\n\r\n")
            if end < 0:
                return
            if not buf.startswith(b"HTTP/1.1 101"):
                self.ready.set_exception(ConnectionError(bytes(buf[:200]).decode("latin-1")))
                self.transport.close()  # type: ignore[union-attr]
                return
            del buf[: end + 4]
            self.upgraded = self.open = True
        while len(buf) >= 2:
            b1 = buf[1] & 0x7F
            head = 2
            if b1 == 126:
                if len(buf) < 4:
                    return
                (b1,) = struct.unpack_from("!H", buf, 2)
                head = 4
            elif b1 == 127:
                if len(buf) < 10:
                    return
                (b1,) = struct.unpack_from("!Q", buf, 2)
                head = 10
            if len(buf) < head + b1:
                return
            opcode = buf[0] & 0x0F
            payload = bytes(buf[head : head + b1])
            del buf[: head + b1]
            if opcode == 1:
                self.on_text(payload)
            elif opcode == 9:  # ping: answer with a pong of the same payload
                self._frame(0xA, payload)
            elif opcode == 8:
                self.transport.close()  # type: ignore[union-attr]
                return

    # -- messages ------------------------------------------------------------------------
    def on_text(self, payload: bytes) -> None:
        s = self.samples
        s.messages += 1
        if payload.startswith(TICK_PREFIX):
            if self.waiting_tick:
                start = len(TICK_PREFIX)
                tick = int(payload[start : payload.index(b",", start)])
                now = _now()
                keep = []
                for ack_tick, sent in self.waiting_tick:
                    if ack_tick <= tick:
                        s.effect.append(now - sent)
                    else:
                        keep.append((ack_tick, sent))
                self.waiting_tick = keep
            return
        if payload.startswith(ACK_PREFIX):
            msg = json.loads(payload)
            sent = self.sent_at.pop(msg["seq"], None)
            if sent is not None:
                s.ack.append(_now() - sent)
                self.waiting_tick.append((msg["tick"], sent))
            return
        if b'"type":"state"' in payload[:40]:
            if not self.ready.done():
                self.ready.set_result(None)
            return
        if b'"type":"error"' in payload[:40]:
            s.errors += 1

    def send_input(self, inp: dict) -> None:
        seq = self.next_seq
        self.next_seq += 1
        text = json.dumps({"v": 1, "type": "input", "seq": seq, "input": inp}).encode()
        self.sent_at[seq] = _now()
        self.samples.sent += 1
        self._frame(0x1, text)

    def _frame(self, opcode: int, payload: bytes) -> None:
        if self.transport is None or self.transport.is_closing():
            return
        n = len(payload)
        if n < 126:
            head = struct.pack("!BB", 0x80 | opcode, 0x80 | n)
        elif n < 65536:
            head = struct.pack("!BBH", 0x80 | opcode, 0x80 | 126, n)
        else:
            head = struct.pack("!BBQ", 0x80 | opcode, 0x80 | 127, n)
        mask = os.urandom(4)
        key = int.from_bytes((mask * (n // 4 + 1))[:n], "big")
        masked = (int.from_bytes(payload, "big") ^ key).to_bytes(n, "big") if n else b""
        self.transport.write(head + mask + masked)

    def close(self) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self._frame(0x8, struct.pack("!H", 1000))
            self.transport.close()


async def participant(client: CheapClient, rate: float, rng: random.Random, stop: asyncio.Event):
    while not stop.is_set():
        await asyncio.sleep(rng.expovariate(rate))
        if stop.is_set() or not client.open:
            return
        client.send_input(random_input(rng))


async def main(ws_base: str, rate: float, seed: int, tokens: list[str]) -> None:
    loop = asyncio.get_running_loop()
    hostport = ws_base.split("://", 1)[1]
    host, port = hostport.rsplit(":", 1)
    samples = Samples()
    clients = []
    for token in tokens:
        path = f"/ws/trial/{token}"
        _, client = await loop.create_connection(
            lambda path=path: CheapClient(hostport, path, samples), host, int(port)
        )
        clients.append(client)
    await asyncio.wait_for(asyncio.gather(*(c.ready for c in clients)), timeout=CONNECT_SECONDS)
    print(json.dumps({"ready": len(clients)}), flush=True)
    stop = asyncio.Event()
    tasks = [
        asyncio.create_task(participant(c, rate, random.Random(seed * 100_003 + i), stop))
        for i, c in enumerate(clients)
    ]
    reader = asyncio.StreamReader()
    await loop.connect_read_pipe(lambda: asyncio.StreamReaderProtocol(reader), sys.stdin)
    t0 = c0 = 0.0
    while True:
        line = (await reader.readline()).decode().strip()
        if line == "measure":
            samples.clear()
            for c in clients:  # inputs sent before the window do not count
                c.sent_at.clear()
                c.waiting_tick.clear()
            t0, c0 = time.perf_counter(), time.process_time()
        elif line in ("stop", ""):
            break
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    stop.set()  # send nothing more; the answers to what was sent may still come
    deadline = time.perf_counter() + 2.0
    while time.perf_counter() < deadline and any(c.sent_at or c.waiting_tick for c in clients):
        await asyncio.sleep(0.05)
    result = {
        "ack": samples.ack,
        "effect": samples.effect,
        "sent": samples.sent,
        "messages": samples.messages,
        "errors": samples.errors,
        "closed": samples.closed,
        "cpu_seconds": cpu,
        "wall_seconds": wall,
        "clients": len(clients),
    }
    print(json.dumps(result), flush=True)
    for c in clients:
        c.close()
    for t in tasks:
        t.cancel()


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), sys.argv[4:]))
