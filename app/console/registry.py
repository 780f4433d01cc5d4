"""The server's studies: one `StudyService` per study record, found by link slug or by code.

The default study (``sartrust serve --protocol FILE``, link ``/study``) is created on the first
start and reused by name afterwards, with the protocol it stored. Studies created on the console
join the registry at once. A participant's code leads to their study (codes are unique across
studies; the code -> study map is kept in memory after the first look-up).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from app.console import studies as records
from app.console.studies import StudyRecord
from app.data.repositories import study as study_repo
from app.live.hosting.leases import xact_lock
from app.live.manager import LiveManager
from app.study.service import StudyService

log = logging.getLogger(__name__)

MAX_CACHED_CODES = 100_000
#: under shared hosting, how often a worker reloads the study records (another worker may have
#: created a study, or paused, closed or retargeted one)
REFRESH_SECONDS = 2.0


#: how often idle participants are looked for (main.dropout_after_minutes is the horizon)
TIMEOUT_SWEEP_SECONDS = 60.0


class StudyRegistry:
    def __init__(self, manager: LiveManager) -> None:
        self.manager = manager
        self.by_slug: dict[str, StudyService] = {}
        self.by_name: dict[str, StudyService] = {}
        self.records: dict[str, StudyRecord] = {}  # by name
        self.default: StudyService | None = None
        self._codes: dict[str, str] = {}
        self._refresher: asyncio.Task[None] | None = None
        self._timeouts: asyncio.Task[None] | None = None

    @classmethod
    async def load(cls, manager: LiveManager, protocol_path: Path | None) -> StudyRegistry:
        registry = cls(manager)
        text, source = records.read_protocol_file(protocol_path)
        # parsed here, not in the writer's thread (which records every trial and consent)
        protocol = await asyncio.to_thread(records.validate, text, source)

        def run() -> tuple[StudyRecord, bool, list[StudyRecord]]:
            with manager.sessions.begin() as s:
                xact_lock(s, "migrate", "default study")  # workers starting together take turns
                default, differs = records.ensure_default(
                    s, text=text, source=source, protocol=protocol
                )
                return default, differs, records.all_studies(s)

        default, differs, every = await manager.writer.run_sync(run)
        if differs:
            log.warning(
                "study %r runs the protocol stored when it was created; %s differs from it. "
                "Give the edited protocol a new `name` to run it as a new study.",
                default.name,
                source,
            )
        for record in every:
            registry._add(record)
        registry.default = registry.by_name[default.name]
        manager.disconnect_hooks.append(registry._disconnected)
        registry._timeouts = asyncio.get_running_loop().create_task(
            registry._time_out(), name="sartrust-timeouts"
        )
        if getattr(manager, "shared", False):
            registry._refresher = asyncio.get_running_loop().create_task(
                registry._refresh(), name="sartrust-studies"
            )
        return registry

    async def _refresh(self) -> None:
        while True:
            await asyncio.sleep(REFRESH_SECONDS)
            try:
                every = await self.manager.read(records.all_studies)
            except Exception:
                log.exception("the study records could not be reloaded")
                continue
            for record in every:
                if record.name not in self.by_name:  # parsed in a thread, not on the loop
                    await asyncio.to_thread(record.protocol)
                self._add(record)

    async def _time_out(self) -> None:
        """Every minute: participants idle past their study's dropout horizon time out."""
        while True:
            for service in list(self.by_name.values()):
                try:
                    codes = await service.time_out_idle()
                except Exception:
                    log.exception(
                        "study %s: idle participants could not be timed out", service.study
                    )
                    continue
                if codes:
                    log.info("study %s: %d participant(s) timed out", service.study, len(codes))
            await asyncio.sleep(TIMEOUT_SWEEP_SECONDS)

    async def _disconnected(self, trial_id: int, policy: dict[str, Any]) -> None:
        """A game's disconnect policy applied: under ``end``, its participation ends."""
        if policy.get("action") != "end":
            return

        def query(s: Session) -> str | None:
            st = study_repo.study_trial_of(s, trial_id)
            if st is None:
                return None
            return study_repo.study_of_participant(s, st.participant_id)

        name = await self.manager.read(query)
        service = self.by_name.get(name) if name is not None else None
        if service is not None:
            code = await service.end_after_disconnect(
                trial_id, policy.get("outcome") or "timed_out"
            )
            if code is not None:
                log.info("study %s: participant ended by the disconnect policy", name)

    async def stop(self) -> None:
        if self._disconnected in self.manager.disconnect_hooks:
            self.manager.disconnect_hooks.remove(self._disconnected)
        if self._timeouts is not None:
            self._timeouts.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._timeouts
            self._timeouts = None
        if self._refresher is not None:
            self._refresher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._refresher
            self._refresher = None

    def _add(self, record: StudyRecord) -> StudyService:
        service = self.by_name.get(record.name)
        if service is None:
            service = StudyService(record.protocol(), self.manager)
            self.by_name[record.name] = service
        service.record = record
        self.by_slug[record.slug] = service
        self.records[record.name] = record
        return service

    def update(self, record: StudyRecord) -> None:
        """A study record changed (status, target) or was created: serve it as it is now."""
        self._add(record)

    def for_slug(self, slug: str) -> StudyService | None:
        return self.by_slug.get(slug)

    async def for_code(self, code: str) -> StudyService | None:
        name = self._codes.get(code)
        if name is None:
            if not isinstance(code, str) or len(code) > 64:
                return None

            def query(s: Session) -> str | None:
                return study_repo.study_of_code(s, code)

            name = await self.manager.read(query)
            if name is None:
                return None
            if len(self._codes) >= MAX_CACHED_CODES:
                self._codes.clear()
            self._codes[code] = name
        return self.by_name.get(name)


def record_of(service: StudyService) -> StudyRecord:
    record: StudyRecord = service.record
    return record


__all__ = ["StudyRegistry", "record_of"]
