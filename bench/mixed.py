"""The study traffic ``bench/load.py --mixed`` adds to the live load: page submissions and
grounding fits, while the demo trials tick.

Before the server starts, :func:`prepare` writes ``n`` study participants who have finished
their practice (four practice trials each, played headless by the engine's scripted human to
their outcome, the same length as a participant's) and wait on the trust survey. During the
measured seconds :func:`drive` keeps two streams going over HTTP, as browsers would:

- a trust-survey submission every ``1 / rate`` seconds: the server reads the participant's
  practice logs and fits theta* (SPEC §5 step 4) before it stores the answer;
- a newcomer every ``1 / rate`` seconds: the study link, consent and instructions (reads and
  writes of the participant flow: three requests).

It reports how many of each completed and their latencies (client side).
"""

from __future__ import annotations

import asyncio
import statistics
import time
from dataclasses import dataclass, field

import httpx

from app.constants import ROBOTS
from app.data.base import utcnow
from app.data.db import make_engine, session_factory, upgrade
from app.data.models import OutcomeRow, RelationalEventRow, Trial, TrialStatus
from app.data.repositories import study as study_repo
from app.data.repositories import trials as trials_repo
from app.data.study_models import StudyTrial
from app.study.flow import Flow, PageKind, completion_code, make_assignment
from app.study.protocol import default_protocol

PRACTICE_TRIALS = 4  # the pool of headless games below; one of them has an inquire


@dataclass
class Prepared:
    """Participants waiting on the trust survey: (code, form URL)."""

    waiting: list[tuple[str, str]] = field(default_factory=list)


def _practice_games(n: int) -> list[tuple[float, int, bool, str, list]]:
    """(end time, end tick, success, reason, events) of ``n`` headless practice trials."""
    from app.game.headless import play_trial
    from app.game.scripted_human import ScriptedHuman

    games = []
    for seed in range(n):
        high, low = ROBOTS if seed % 2 == 0 else ROBOTS[::-1]
        human = ScriptedHuman(seed, trust={high: 0.8, low: 0.3})
        game, _ = play_trial(seed, {high: 0.9, low: 0.1}, human=human)
        outcome = game.outcome
        assert outcome is not None
        games.append(
            (outcome.time, game.tick, outcome.success, outcome.reason, list(game.relational_log))
        )
    return games


def prepare(db_url: str, n: int) -> Prepared:
    """Write ``n`` participants at the trust survey, each with finished practice trials."""
    upgrade(db_url)
    protocol = default_protocol()
    games = _practice_games(PRACTICE_TRIALS)
    engine = make_engine(db_url)
    sessions = session_factory(engine)
    out = Prepared()
    try:
        with sessions.begin() as s:
            for i in range(n):
                assignment = make_assignment(protocol, 1000 + i, i % 2)
                flow = Flow(protocol, assignment.condition_order)
                practice = next(k for k, p in enumerate(flow.pages) if p.kind is PageKind.PRACTICE)
                survey = next(
                    k for k, p in enumerate(flow.pages) if p.kind is PageKind.TRUST_SURVEY
                )
                code = f"benchmixed{i:06d}xxxxxx"
                row = study_repo.insert_participant(
                    s, study=protocol.name, code=code, seed=1000 + i, order_row=i % 2,
                    assignment=assignment.to_dict(), condition_order=assignment.condition_order,
                    params={}, completion_code=completion_code(protocol, bytes(8)),
                    first_page=flow.pages[0].slug,
                )  # fmt: skip
                for index in range(1, PRACTICE_TRIALS + 1):
                    end, tick, success, reason, events = games[(i + index) % len(games)]
                    fields = {
                        "seed": assignment.practice_seeds[index - 1],
                        "settings": protocol.game.model_dump(mode="json"),
                        "autonomy": dict(assignment.practice_autonomy), "repair": {},
                        "session_id": row.session_id, "kind": "practice", "label": None,
                        "controller": None, "controller_config": {},
                    }  # fmt: skip
                    trial = trials_repo.insert_trial(s, fields, token=f"{code}-{index}")
                    trial.status, trial.tick, trial.time = str(TrialStatus.ENDED), tick, end
                    trial.ended_at = utcnow()
                    s.add_all(
                        RelationalEventRow(
                            trial_id=trial.id, tick=round(e.time * 10), position=k,
                            time=e.time, sender=e.sender, receiver=e.receiver, type=e.type,
                            weight=e.weight, data={},
                        )
                        for k, e in enumerate(events)
                    )  # fmt: skip
                    n_commands = sum(e.type in ("inquire", "instruct") for e in events)
                    s.add(
                        OutcomeRow(
                            trial_id=trial.id, tick=tick, time=end, success=success,
                            reason=reason, n_commands=n_commands, data={},
                        )
                    )  # fmt: skip
                    s.add(
                        StudyTrial(
                            participant_id=row.id, trial_id=trial.id, phase="practice",
                            position=practice, index=index, seed=trial.seed,
                        )
                    )  # fmt: skip
                row.position = survey
                row.practice_started = row.practice_done = PRACTICE_TRIALS
                out.waiting.append((code, f"/p/{code}/{survey}/{flow.pages[survey].slug}"))
        with sessions() as s:  # the trials must not be taken for live ones
            assert all(t.status == "ended" for t in s.query(Trial).all())
    finally:
        engine.dispose()
    return out


@dataclass
class MixedResult:
    fits: list[float] = field(default_factory=list)  # s per trust-survey submission
    walks: list[float] = field(default_factory=list)  # s per newcomer (3 requests)
    errors: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        def ms(values: list[float]) -> float | None:
            return round(1000 * statistics.median(values), 1) if values else None

        return {
            "fits": len(self.fits),
            "fit_request_p50_ms": ms(self.fits),
            "newcomers": len(self.walks),
            "newcomer_p50_ms": ms(self.walks),
            "errors": self.errors[:3],
            "n_errors": len(self.errors),
        }


async def drive(base: str, prepared: Prepared, rate: float, stop: asyncio.Event) -> MixedResult:
    """Run both streams until ``stop`` is set."""
    result = MixedResult()
    async with httpx.AsyncClient(base_url=base, timeout=60) as http:

        async def fits() -> None:
            for code, url in prepared.waiting:
                if stop.is_set():
                    return
                t0 = time.perf_counter()
                r = await http.post(url, data={"r1": "8", "r2": "3"})
                if r.status_code != 303:
                    result.errors.append(f"trust survey {code}: {r.status_code}")
                else:
                    result.fits.append(time.perf_counter() - t0)
                await asyncio.sleep(max(0.0, 1 / rate - (time.perf_counter() - t0)))

        async def newcomers() -> None:
            i = 0
            while not stop.is_set():
                t0 = time.perf_counter()
                try:
                    link = f"/study?PROLIFIC_PID=benchnew{i:06d}"
                    r = await http.get(link)  # the consent page
                    if r.status_code != 200:
                        raise RuntimeError(f"study link: {r.status_code}")
                    r = await http.post(link, data={"agree": "yes"})
                    instructions = r.headers["location"]
                    r = await http.post(instructions, data={})
                    if r.status_code != 303:
                        raise RuntimeError(f"instructions: {r.status_code}")
                    result.walks.append(time.perf_counter() - t0)
                except (KeyError, RuntimeError, httpx.HTTPError) as exc:
                    result.errors.append(f"newcomer {i}: {exc!r}")
                i += 1
                await asyncio.sleep(max(0.0, 1 / rate - (time.perf_counter() - t0)))

        tasks = [asyncio.create_task(fits()), asyncio.create_task(newcomers())]
        await stop.wait()
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    return result


__all__ = ["MixedResult", "Prepared", "drive", "prepare"]
