"""A logged participant replayed headless: the same answers and the same inputs at the same ticks.

`load_logged(engine, code)` reads what a study database holds of one participant — the seed of
their assignment, their answers page by page, and every input they sent with the tick it
applied at, trial by trial — and `ReplayPerson` gives them back to `take_part`, so the headless
path runs the same participant again through the server's study code. What the headless run
stores then equals what the server stored (events, trust windows, autonomy changes), which
`tests/simulation/` checks: the headless path is the server's, minus the sockets and the clock.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.orm import Session

from app.data.models import InputSource
from app.data.repositories import study as study_repo
from app.data.repositories import trials as trials_repo
from app.simulation.headless import HeadlessManager, play_trial
from app.study.flow import PageKind
from app.study.participant import ParticipantView
from app.study.protocol import Protocol


@dataclass
class LoggedParticipant:
    code: str
    seed: int
    params: dict[str, str]
    condition_order: list[str]
    #: page position -> [(item, value, trial)] as stored
    answers: dict[int, list[tuple[str, str, int | None]]]
    #: per trial played, in the order created: tick -> the participant's input dicts
    inputs: list[dict[int, list[dict[str, Any]]]]


def load_logged(engine: Engine, code: str) -> LoggedParticipant:
    with Session(engine) as s:
        p = study_repo.participant_anywhere(s, code)
        if p is None:
            raise LookupError(f"no participant {code}")
        answers: dict[int, list[tuple[str, str, int | None]]] = defaultdict(list)
        for a in study_repo.answers(s, p.id):
            answers[a.position].append((a.item, a.value, a.trial))
        inputs = []
        for st in study_repo.study_trials(s, p.id):
            by_tick: dict[int, list[dict[str, Any]]] = defaultdict(list)
            for row in trials_repo.inputs_from(s, st.trial_id, InputSource.PARTICIPANT):
                by_tick[row.tick].append(dict(row.payload))
            inputs.append(dict(by_tick))
        return LoggedParticipant(
            p.code,
            int(p.seed),
            dict(p.params or {}),
            list(p.condition_order),
            dict(answers),
            inputs,
        )


class ReplayPerson:
    """Takes part as the logged participant did: their answers, their inputs at their ticks."""

    def __init__(self, logged: LoggedParticipant) -> None:
        self.logged = logged
        self._trial = 0

    def form(self, protocol: Protocol, p: ParticipantView) -> dict[str, str]:
        page, state = p.page, p.state
        stored = self.logged.answers.get(state.position, [])
        if page.kind is PageKind.CONSENT:
            return {"agree": "yes"}
        if page.kind is PageKind.PRACTICE:
            if p.flow.practice_probe_pending(state):
                return {i: v for i, v, t in stored if t == state.practice_done}
            played = sum(1 for i, _, _ in stored if i == "practice_trials")
            done = next((int(v) for i, v, _ in stored if i == "practice_trials"), None)
            if played and done is not None and state.practice_done >= done:
                return {"choice": "done"}
            return {"choice": "another"}
        if page.kind is PageKind.PREFERENCE:
            (choice,) = (v for i, v, _ in stored if i == "preference")
            return {"preference": p.flow.label(choice)}
        return {i: v for i, v, _ in stored}

    async def play(self, manager: HeadlessManager, token: str, condition: str | None) -> None:
        inputs = self.logged.inputs[self._trial]
        self._trial += 1
        # the inputs the participant sent after seeing tick k applied at tick k + 1
        await play_trial(manager, token, lambda view: inputs.get(int(view["tick"]) + 1, []))


__all__ = ["LoggedParticipant", "ReplayPerson", "load_logged"]
