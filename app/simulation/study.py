"""A whole study headless: synthetic participants through the server's own study code.

Each participant enters through `StudyService.enter` (the server's counterbalancing), moves
page by page with `Flow.submit` / `Flow.trial_finished` and `StudyService.save` (the same
transitions and answers the web pages store), is grounded by `StudyService.ground` after the
trust survey, and plays each trial in a room created by `StudyService.ensure_trial` (the same
controller, filter and strategies) and stepped by `app.simulation.headless.play_trial`. The
database is a real one (`--db`), so `sartrust export` / `analyze` read it as they read a
study with people.

`trust_source` (`--trust-source`) says where the strategies that act on trust take it from:
`filter` (the default: the live filter, SPEC §4), `latent` (the synthetic participant's own
latent trust at each window's end: what a perfect inference would give, the strategy's ceiling)
or `constant` (the trust reported after practice, for ever: no inference; `constant:G` a fixed
G in [0, 1]). The filter runs and is stored in every case; baseline games are unchanged.
"""

from __future__ import annotations

import asyncio
import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from app.data.db import make_engine, upgrade
from app.live.settings import LiveSettings
from app.participants import SyntheticParticipant
from app.participants.participant import INTERMISSION
from app.participants.traits import participant_seed
from app.simulation.answers import page_form
from app.simulation.headless import HeadlessManager, play_trial
from app.study import controller as study_controller
from app.study.controller import study_controllers
from app.study.flow import PageKind
from app.study.protocol import Protocol as StudyProtocol
from app.study.service import ParticipantView, StudyService


@dataclass(frozen=True)
class SimulatedParticipant:
    index: int
    seed: int
    code: str
    status: str
    trials: int


class Person(Protocol):
    """Who takes part: answers each page and plays each trial (synthetic, or a replay)."""

    def form(self, protocol: StudyProtocol, p: ParticipantView) -> dict[str, str]: ...

    async def play(self, manager: HeadlessManager, token: str, condition: str | None) -> None: ...


def parse_trust_source(text: str) -> dict[str, Any] | None:
    """`filter` | `latent` | `constant` | `constant:G` as a controller's `trust_source`."""
    kind, _, value = text.strip().partition(":")
    if kind == "filter" and not value:
        return None
    if kind == "latent" and not value:
        return {"kind": "latent"}
    if kind == "constant":
        if not value:
            return {"kind": "constant", "value": None}
        try:
            g = float(value)
        except ValueError:
            g = float("nan")
        if not 0.0 <= g <= 1.0:
            raise ValueError(f"trust source {text!r}: the constant must be in [0, 1]")
        return {"kind": "constant", "value": g}
    raise ValueError(f"unknown trust source {text!r}; known: filter, latent, constant, constant:G")


class SyntheticPerson:
    """A `SyntheticParticipant` as a `Person`; its latent trust is stored with each trial."""

    def __init__(self, person: SyntheticParticipant, window: float, memory: float) -> None:
        self.person = person
        self.window = window
        self.memory = memory
        self._playing = False
        self._start: dict[str, float] = {}

    def latent_level(self, robot: str, t: float) -> float:
        """Its latent trust in `robot` at time `t` of the trial being set up or played.

        At t = 0 before the trial is played: the trust it will start with (relaxed over the
        intermission, as `start_trial` will); at t = 0 during the trial: the trust it started
        with; later, the trust in force now (a window's end)."""
        if t <= 0.0:
            if self._playing:
                return self._start[robot]
            trust = self.person.trust
            if self.person.trials:
                trust = copy.deepcopy(trust)
                trust.relax(INTERMISSION)
            return float(trust.level[robot])
        return float(self.person.trust.level[robot])

    def form(self, protocol: StudyProtocol, p: ParticipantView) -> dict[str, str]:
        return page_form(self.person, protocol, p.flow, p.state, p.page)

    async def play(self, manager: HeadlessManager, token: str, condition: str | None) -> None:
        player = self.person.start_trial(condition, memory=self.memory)
        self._start, self._playing = dict(self.person.trust.level), True
        try:
            await play_trial(
                manager,
                token,
                lambda view: [i.to_dict() for i in player.decide(view)],
                latent=lambda: player.trust_windows(self.window),
                latent_data={"model": "app.participants", "seed": self.person.seed},
            )
        finally:
            self._playing = False
        self.person.end_trial(player)


async def take_part(
    service: StudyService, person: Person, params: dict[str, str], seed: int | None
) -> ParticipantView:
    """`person` from the entry link to the debrief, through the server's study code."""
    assert isinstance(service.manager, HeadlessManager)
    p: ParticipantView = await service.enter(params, seed=seed)
    unregister = None
    source = service.trials.trust_source
    if source is not None and source.get("kind") == "latent":
        latent = getattr(person, "latent_level", None)
        if latent is None:
            raise ValueError("a latent trust source needs synthetic participants")
        unregister = study_controller.register_latent(p.code, latent)
    try:
        return await _take_part(service, person, p)
    finally:
        if unregister is not None:
            unregister()


async def _take_part(service: StudyService, person: Person, p: ParticipantView) -> ParticipantView:
    protocol = service.protocol
    manager = service.manager
    assert isinstance(manager, HeadlessManager)
    while p.page.kind is not PageKind.DEBRIEF:
        page = p.page
        if page.kind is PageKind.TRIAL or p.flow.practice_playing(p.state):
            trial = await service.ensure_trial(p)
            if not service.trial_closed(trial):
                await person.play(manager, trial.token, page.condition)
            found = await service.current_trial(p)
            status = found[1].status if found is not None else "ended"
            missed = await service.missed_questions(found[1].id) if found is not None else 0
            new = p.flow.trial_finished(p.state, p.state.position, missed)
            p = await service.save(p, new, reason=f"trial {status}")
            continue
        sub = p.flow.submit(p.state, p.state.position, person.form(protocol, p))
        extra: dict[str, Any] = {}
        if sub.reported_trust is not None:  # the trust survey: ground the participant's filter
            extra["reported_trust"] = sub.reported_trust
            extra["grounding"] = await service.ground(p, sub.reported_trust)
        p = await service.save(
            p,
            sub.state,
            reason=f"submitted {page.kind.value}",
            answers=sub.answers,
            extra=extra,
            trial=sub.trial,
        )
    return p


async def run_participant(
    service: StudyService, index: int, seed: int, *, study_id: str = "simulate"
) -> SimulatedParticipant:
    """Synthetic participant `index` of the study simulated with `seed`."""
    protocol = service.protocol
    pseed = participant_seed(seed, index)
    person = SyntheticParticipant(pseed, protocol.participants)
    params = {"PROLIFIC_PID": f"sim{seed}x{index}", "STUDY_ID": study_id, "SESSION_ID": f"s{index}"}
    p = await take_part(
        service,
        SyntheticPerson(person, protocol.trust.window, protocol.trust.memory),
        params,
        seed=pseed ^ 0x5EED,  # the assignment's seed
    )
    return SimulatedParticipant(index, pseed, p.code, p.status, len(person.trials))


def headless_manager(protocol: StudyProtocol, db_url: str) -> HeadlessManager:
    """A headless manager for `db_url` (one core: the SQL and the grounding fits in threads)."""
    engine = make_engine(db_url, sqlite_synchronous="NORMAL")
    live = LiveSettings.model_validate(
        {**protocol.live.model_dump(), "writer": "thread", "compute": "thread"}
    )
    return HeadlessManager(engine=engine, live=live, controllers=study_controllers())


async def run_participants(
    protocol: StudyProtocol,
    db_url: str,
    indices: list[int],
    seed: int,
    *,
    progress: Callable[[SimulatedParticipant], None] | None = None,
    trust_source: str = "filter",
) -> list[SimulatedParticipant]:
    """Participants `indices` one after the other into the study database `db_url`."""
    source = parse_trust_source(trust_source)
    manager = headless_manager(protocol, db_url)
    engine = manager.engine
    await manager.start()
    service = StudyService(protocol, manager)
    service.trials.trust_source = source
    done = []
    try:
        for i in indices:
            result = await run_participant(service, i, seed)
            done.append(result)
            if progress is not None:
                progress(result)
    finally:
        await manager.stop()
        engine.dispose()
    return done


def _job(args: tuple[StudyProtocol, str, list[int], int, str]) -> list[SimulatedParticipant]:
    protocol, db_url, indices, seed, trust_source = args
    return asyncio.run(run_participants(protocol, db_url, indices, seed, trust_source=trust_source))


def simulate_study(
    protocol: StudyProtocol,
    db_url: str,
    n: int,
    *,
    seed: int = 0,
    jobs: int = 1,
    progress: Callable[[SimulatedParticipant], None] | None = None,
    trust_source: str = "filter",
) -> list[SimulatedParticipant]:
    """`n` synthetic participants through the study of `protocol`, stored in `db_url`.

    `trust_source`: where the strategies take trust from (`parse_trust_source`).

    With `jobs` > 1 the participants are split over that many processes writing the same
    database; the participants are the same, but which counterbalancing row each gets depends
    on the order they enter, so only `jobs=1` reproduces a study exactly.
    """
    if n < 1:
        raise ValueError("need at least one participant")
    parse_trust_source(trust_source)  # a bad source is refused before anything is written
    upgrade(db_url)
    if jobs <= 1:
        return asyncio.run(
            run_participants(
                protocol, db_url, list(range(n)), seed, progress=progress, trust_source=trust_source
            )
        )
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    chunks = [list(range(j, n, jobs)) for j in range(jobs)]
    out: list[SimulatedParticipant] = []
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        futures = []
        for chunk in chunks:
            for i in chunk:
                futures.append(pool.submit(_job, (protocol, db_url, [i], seed, trust_source)))
        for fut in as_completed(futures):
            for result in fut.result():
                out.append(result)
                if progress is not None:
                    progress(result)
    return sorted(out, key=lambda r: r.index)


__all__ = [
    "Person",
    "SimulatedParticipant",
    "SyntheticPerson",
    "headless_manager",
    "parse_trust_source",
    "participant_seed",
    "run_participant",
    "run_participants",
    "simulate_study",
    "take_part",
]
