"""Named locks that hold across the workers of a shared PostgreSQL database.

``async with locks.hold("participant", code):`` keeps two requests of one participant from
interleaving whichever workers they reach. In one process (``hosting.mode = "single"``, SQLite
or PostgreSQL) an asyncio lock per name is all it takes. Under shared hosting the asyncio lock
is taken first (so the requests of one worker queue in memory, not on connections), then a
PostgreSQL session advisory lock on a connection of a small pool of its own, polled with
``pg_try_advisory_lock`` (no thread ever blocks in the database), released with
``pg_advisory_unlock_all`` before the connection goes back to its pool.

Locks that need only one transaction take :func:`app.live.hosting.leases.xact_lock` instead.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from sqlalchemy import Connection, Engine, create_engine

from app.data.repositories import hosting as hosting_repo
from app.live.hosting.leases import lock_key

#: seconds between two tries of a lock another worker holds
POLL = 0.01


class Locks:
    def __init__(self, engine: Engine, *, shared: bool) -> None:
        self.shared = shared and engine.dialect.name == "postgresql"
        self._url = engine.url
        self._engine: Engine | None = None
        self._local: dict[tuple[str, str], asyncio.Lock] = {}
        self._users: dict[tuple[str, str], int] = {}
        self._executor: ThreadPoolExecutor | None = None

    def _db(self) -> Engine:
        if self._engine is None:
            self._engine = create_engine(
                self._url, pool_size=4, max_overflow=28, isolation_level="AUTOCOMMIT"
            )
            self._executor = ThreadPoolExecutor(max_workers=4, thread_name_prefix="sartrust-lock")
        return self._engine

    async def _run(self, fn: Any, *args: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(self._executor, fn, *args)

    @contextlib.asynccontextmanager
    async def hold(self, kind: str, key: str) -> AsyncIterator[None]:
        name = (kind, key)
        local = self._local.setdefault(name, asyncio.Lock())
        self._users[name] = self._users.get(name, 0) + 1
        try:
            async with local:
                if not self.shared:
                    yield
                else:
                    async with self._advisory(kind, key):
                        yield
        finally:
            self._users[name] -= 1
            if not self._users[name]:  # nobody holds or waits: forget it
                del self._users[name]
                self._local.pop(name, None)

    @contextlib.asynccontextmanager
    async def _advisory(self, kind: str, key: str) -> AsyncIterator[None]:
        engine = self._db()
        lock = lock_key(kind, key)
        conn: Connection = await self._run(engine.connect)
        try:
            while not await self._run(hosting_repo.try_lock, conn, lock):
                await asyncio.sleep(POLL)
            yield
        finally:
            # in a thread that finishes even if this task is cancelled meanwhile
            await asyncio.shield(self._run(self._release, conn))

    @staticmethod
    def _release(conn: Connection) -> None:
        try:
            hosting_repo.unlock_all(conn)
        except Exception:
            conn.invalidate()  # a broken connection: the server dropped its locks with it
        finally:
            conn.close()

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True)
        if self._engine is not None:
            self._engine.dispose()


__all__ = ["Locks"]
