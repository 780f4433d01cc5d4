"""A whole study headless: synthetic participants through the server's own study code.

Each participant enters through `StudyService.enter` (the server's counterbalancing), moves
page by page with `Flow.submit` / `Flow.trial_finished` and `StudyService.save` (the same
transitions and answers the web pages store), is grounded by `StudyService.ground` after the
trust survey, and plays each trial in a room created by `StudyService.ensure_trial` (the same
controller, filter and strategies) and stepped by `app.simulation.headless.play_trial`. The
database is a real one (`--db`), so `sartrust export` / `analyze` read it as they read a
study with people.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.constants import SEED_MAX, SeedStream
from app.data.db import make_engine, upgrade
from app.live.settings import LiveSettings
from app.participants import SyntheticParticipant
from app.simulation.answers import page_form
from app.simulation.headless import HeadlessManager, play_trial
from app.study.flow import PageKind
from app.study.protocol import Protocol
from app.study.service import ParticipantView, StudyService


def participant_seed(seed: int, index: int) -> int:
    """The seed of participant `index` of a study simulated with `seed`."""
    rng = np.random.default_rng([int(seed), int(index), int(SeedStream.SIMULATED)])
    return int(rng.integers(SEED_MAX))


@dataclass(frozen=True)
class SimulatedParticipant:
    index: int
    seed: int
    code: str
    status: str
    trials: int


async def run_participant(
    service: StudyService, index: int, seed: int, *, study_id: str = "simulate"
) -> SimulatedParticipant:
    """Participant `index` (seeded by `seed`) from the entry link to the debrief."""
    protocol = service.protocol
    pseed = participant_seed(seed, index)
    person = SyntheticParticipant(pseed, protocol.participants)
    p: ParticipantView = await service.enter(
        {"PROLIFIC_PID": f"sim{seed}x{index}", "STUDY_ID": study_id, "SESSION_ID": f"s{index}"},
        seed=participant_seed(seed, index) ^ 0x5EED,
    )
    trials = 0
    memory = protocol.trust.memory
    while p.page.kind is not PageKind.DEBRIEF:
        page = p.page
        if page.kind is PageKind.TRIAL or p.flow.practice_playing(p.state):
            trial = await service.ensure_trial(p)
            if not service.trial_closed(trial):
                player = person.start_trial(page.condition, memory=memory)
                await play_trial(
                    service.manager,  # type: ignore[arg-type]
                    trial.token,
                    lambda view, pl=player: [i.to_dict() for i in pl.decide(view)],
                    latent=lambda pl=player: pl.trust_windows(protocol.trust.window),
                    latent_data={"model": "app.participants", "seed": pseed},
                )
                person.end_trial(player)
                trials += 1
            found = await service.current_trial(p)
            status = found[1].status if found is not None else "ended"
            new = p.flow.trial_finished(p.state, p.state.position)
            p = await service.save(p, new, reason=f"trial {status}")
            continue
        form = page_form(person, protocol, p.flow, p.state, page)
        sub = p.flow.submit(p.state, p.state.position, form)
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
    return SimulatedParticipant(index, pseed, p.code, p.status, trials)


async def run_participants(
    protocol: Protocol,
    db_url: str,
    indices: list[int],
    seed: int,
    *,
    progress: Callable[[SimulatedParticipant], None] | None = None,
) -> list[SimulatedParticipant]:
    """Participants `indices` one after the other into the study database `db_url`."""
    engine = make_engine(db_url, sqlite_synchronous="NORMAL")
    # one core: the SQL and the grounding fits in threads of this process
    live = LiveSettings.model_validate(
        {**protocol.live.model_dump(), "writer": "thread", "compute": "thread"}
    )
    manager = HeadlessManager(engine=engine, live=live)
    await manager.start()
    service = StudyService(protocol, manager)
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


def _job(args: tuple[Protocol, str, list[int], int]) -> list[SimulatedParticipant]:
    protocol, db_url, indices, seed = args
    return asyncio.run(run_participants(protocol, db_url, indices, seed))


def simulate_study(
    protocol: Protocol,
    db_url: str,
    n: int,
    *,
    seed: int = 0,
    jobs: int = 1,
    progress: Callable[[SimulatedParticipant], None] | None = None,
) -> list[SimulatedParticipant]:
    """`n` synthetic participants through the study of `protocol`, stored in `db_url`.

    With `jobs` > 1 the participants are split over that many processes writing the same
    database; the participants are the same, but which counterbalancing row each gets depends
    on the order they enter, so only `jobs=1` reproduces a study exactly.
    """
    if n < 1:
        raise ValueError("need at least one participant")
    upgrade(db_url)
    if jobs <= 1:
        return asyncio.run(
            run_participants(protocol, db_url, list(range(n)), seed, progress=progress)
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
                futures.append(pool.submit(_job, (protocol, db_url, [i], seed)))
        for fut in as_completed(futures):
            for result in fut.result():
                out.append(result)
                if progress is not None:
                    progress(result)
    return sorted(out, key=lambda r: r.index)


__all__ = [
    "SimulatedParticipant",
    "participant_seed",
    "run_participant",
    "run_participants",
    "simulate_study",
]
