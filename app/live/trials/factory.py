"""New trials and their rooms: rows inserted, games built from a trial's fields, rooms made and
registered. :class:`TrialFactory` is one of the parts :class:`~app.live.manager.LiveManager` is
composed of; it sees of the manager only what :class:`TrialFactoryHost` names."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Mapping
from datetime import datetime
from typing import TYPE_CHECKING, Any, Protocol

from sqlalchemy.orm import Session, sessionmaker

from app.data.models import LIVE_STATUSES, Trial, TrialStatus
from app.data.repositories import trials as trials_repo
from app.live.hosting import leases as hosting
from app.live.metrics import LiveMetrics
from app.live.refs import DEFAULT_AUTONOMY, TrialRef, new_token
from app.live.rooms.controller import ControllerRegistry
from app.live.rooms.room import TrialRoom
from app.live.settings import LiveSettings
from app.live.storage.writer import Writer

if TYPE_CHECKING:
    from app.game.engine import Game

log = logging.getLogger(__name__)


def build_game(fields: Mapping[str, Any]) -> Game:
    """A trial's game at tick 0 from its columns (app.game.stored.build_game)."""
    from app.game.stored import build_game as build

    return build(fields)


class TrialFactoryHost(Protocol):
    """What making trials and rooms needs of the live manager."""

    live: LiveSettings
    metrics: LiveMetrics
    sessions: sessionmaker[Session]
    writer: Writer
    controllers: ControllerRegistry
    shared: bool
    rooms: dict[str, TrialRoom]

    def loop_time(self) -> float: ...

    def on_room_status(self, room: TrialRoom, old: TrialStatus, new: TrialStatus) -> None: ...

    def expedite(self, room: TrialRoom) -> None: ...


class TrialFactory:
    """New trials (their rows) and the rooms of trials, new or recovered."""

    def __init__(self, host: TrialFactoryHost) -> None:
        self.host = host
        self._demo_lock = asyncio.Lock()

    async def create_trial(
        self,
        *,
        seed: int,
        settings: Any = None,
        autonomy: dict[str, float] | None = None,
        repair: dict[str, list[str]] | None = None,
        session_id: int | None = None,
        kind: str = "demo",
        label: str | None = None,
        controller: str | None = None,
        controller_config: dict[str, Any] | None = None,
        on_disconnect: dict[str, Any] | None = None,
        created_at: datetime | None = None,
    ) -> TrialRoom | TrialRef:
        """A new trial (status pending) and its room; it starts when its participant connects.

        Under shared hosting no room is made here: a :class:`TrialRef` (id, token, kind) is
        returned, and the worker the participant's socket reaches hosts the trial.

        ``settings`` is an ``app.game.settings.GameSettings`` (default: the SPEC's); ``autonomy``
        maps each robot to its initial level; ``repair`` each robot to its initial strategies;
        ``controller`` names a registered :class:`~app.live.rooms.controller.TrialController`;
        ``on_disconnect`` is its disconnect policy (:mod:`app.live.policy`; None: invalid after
        ``live.pause_limit``); ``created_at`` the record's creation time (default: now).
        """
        from app.game.settings import GameSettings

        gs = settings if settings is not None else GameSettings()
        self.host.controllers.make(controller, controller_config)  # fail now on an unknown name
        fields = {
            "seed": int(seed),
            "settings": gs.model_dump(mode="json"),
            "autonomy": dict(autonomy or DEFAULT_AUTONOMY),
            "repair": {r: sorted(v) for r, v in (repair or {}).items()},
            "session_id": session_id,
            "kind": kind,
            "label": label,
            "controller": controller,
            "controller_config": dict(controller_config or {}),
            "on_disconnect": dict(on_disconnect) if on_disconnect else None,
        }
        if created_at is not None:  # a caller that reads the trial's own timestamp (the study)
            fields["created_at"] = created_at
        # build the game first: bad settings/autonomy fail before anything is written
        self._build_game(fields)
        trial = await self.host.writer.run_sync(lambda: self.insert_trial(fields))
        if self.host.shared:
            return TrialRef(trial.id, trial.token, trial.kind)
        return self.make_room(trial)

    async def create_demo_trial(self, *, seed: int, **kwargs: Any) -> TrialRoom | TrialRef | None:
        """Like :meth:`create_trial` for ``kind="demo"``; None when the demo cap is reached.

        Under shared hosting the cap counts the live demo trials of every worker, in the
        database, under an advisory lock that makes count and insert one step cluster-wide."""
        if self.host.shared:
            return await self._create_shared_demo(seed, **kwargs)
        async with self._demo_lock:
            if self.demo_trials_live() >= self.host.live.demo_max_trials:
                return None
            return await self.create_trial(seed=seed, kind="demo", **kwargs)

    def insert_trial(self, fields: dict[str, Any], *, replaces_id: int | None = None) -> Trial:
        """Write a new pending trial (blocking: call it in the writer thread or at start-up)."""
        with self.host.sessions.begin() as s:
            return trials_repo.insert_trial(s, fields, token=new_token(), replaces_id=replaces_id)

    def demo_trials_live(self) -> int:
        """The demo trials live in this process's rooms."""
        return sum(
            1
            for r in self.host.rooms.values()
            if r.kind == "demo" and r.status in LIVE_STATUSES and not r.failed
        )

    @staticmethod
    def _build_game(fields: Mapping[str, Any]) -> Game:
        return build_game(fields)

    async def _create_shared_demo(self, seed: int, **kwargs: Any) -> TrialRef | None:
        from app.game.settings import GameSettings

        gs = kwargs.pop("settings", None) or GameSettings()
        fields = {
            "seed": int(seed),
            "settings": gs.model_dump(mode="json"),
            "autonomy": dict(kwargs.pop("autonomy", None) or DEFAULT_AUTONOMY),
            "repair": {r: sorted(v) for r, v in (kwargs.pop("repair", None) or {}).items()},
            "session_id": kwargs.pop("session_id", None),
            "kind": "demo",
            "label": kwargs.pop("label", None),
            "controller": None,
            "controller_config": {},
        }
        if kwargs:
            raise TypeError(f"unexpected arguments {sorted(kwargs)}")
        self._build_game(fields)
        cap = self.host.live.demo_max_trials

        def insert() -> TrialRef | None:
            with self.host.sessions.begin() as s:
                hosting.xact_lock(s, "demo", "demo")
                if trials_repo.live_count_of_kind(s, "demo") >= cap:
                    return None
                trial = trials_repo.insert_trial(s, fields, token=new_token())
                return TrialRef(trial.id, trial.token, trial.kind)

        return await self.host.writer.run_sync(insert)

    def make_room(self, trial: Trial) -> TrialRoom:
        room = self.build_room(trial)
        self.host.rooms[room.token] = room
        return room

    def build_room(self, trial: Trial) -> TrialRoom:
        """``trial``'s room at tick 0, not registered (any thread: nothing else can reach it)."""
        fields = {
            "seed": trial.seed,
            "settings": trial.settings,
            "autonomy": trial.autonomy,
            "repair": trial.repair,
        }
        name, config = trial.controller, dict(trial.controller_config or {})
        room = TrialRoom(
            trial_id=trial.id,
            token=trial.token,
            kind=trial.kind,
            game=self._build_game(fields),
            status=TrialStatus(trial.status),
            live=self.host.live,
            metrics=self.host.metrics,
            submit=self.host.writer.submit,
            on_status=self.host.on_room_status,
            controller=self.host.controllers.make(trial.controller, trial.controller_config),
            controller_config=dict(trial.controller_config or {}),
            loop_time=self.host.loop_time,
            rebuild=lambda: (self._build_game(fields), self.host.controllers.make(name, config)),
            on_input=self.host.expedite if self.host.live.early_input_ticks else None,
            on_disconnect=dict(trial.on_disconnect) if trial.on_disconnect else None,
        )
        return room
