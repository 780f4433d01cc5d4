"""What the load benchmarks (``bench/load.py``, ``bench/shard.py``) share to set up a run: the
servers' environment and the end of the load-client processes."""

from __future__ import annotations

import asyncio


def server_env(n: int, checkpoint_ticks: int) -> dict[str, str]:
    """The environment of a server (or worker) under the load of ``n`` demo trials."""
    return {
        "SARTRUST_METRICS_ENABLED": "1",
        "SARTRUST_LIVE__DEMO_MAX_TRIALS": str(n + 10),
        "SARTRUST_LIVE__PAUSE_LIMIT": "3600",
        "SARTRUST_LIVE__CHECKPOINT_TICKS": str(checkpoint_ticks),
        # every load client comes from one address, so its per-address limits are lifted
        "SARTRUST_LIMITS__DEMO_TRIALS": "100000/hour",
        "SARTRUST_LIMITS__WEBSOCKET_CONNECTS": "100000/minute",
        "SARTRUST_LIMITS__STUDY_ENTRIES": "100000/hour",
        "SARTRUST_LIMITS__PAGES": "100000/minute",
    }


async def stop_clients(clients: list[asyncio.subprocess.Process]) -> None:
    """Kill the load-client processes still running (by PID: only those this run started)."""
    for c in clients:
        if c.returncode is None:
            c.kill()
            await c.wait()
