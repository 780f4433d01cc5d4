"""The trials a participant plays: the one of the current page (created on its first visit) and
the controller configuration of a main-phase trial, carried over from the condition's last one."""

from __future__ import annotations

from datetime import datetime
from typing import TYPE_CHECKING, Any

from sqlalchemy.orm import Session

from app.autonomy.loop import LoopState
from app.data.base import aware, utcnow
from app.data.models import Trial, TrialStatus
from app.data.repositories import study as study_repo
from app.data.repositories import trials as trials_repo
from app.data.study_models import StudyTrial
from app.study import controller as study_controller
from app.study.flow import ROBOTS, PageKind, TrialSlot, scaled
from app.study.participant import ParticipantView
from app.trust.priors import probe_update
from app.trust.registry import DYNAMICS

if TYPE_CHECKING:
    from app.live.manager import LiveManager
    from app.study.protocol import Protocol


def game_settings(protocol: Protocol, phase: str) -> Any:
    """The game settings of a game of `phase`: the protocol's, with the in-game attention
    question at its times when ``attention_checks.in_game`` asks it in that phase."""
    check = protocol.attention_checks.in_game
    if not check.enabled or phase not in check.phases:
        return protocol.game
    return protocol.game.model_copy(
        update={"presence_checks": list(check.at), "presence_window": check.respond_within}
    )


class StudyTrials:
    """Creates and finds participants' trials; reads run in the manager's reader threads."""

    def __init__(self, protocol: Protocol, manager: LiveManager) -> None:
        self.protocol = protocol
        self.manager = manager
        #: where a simulated study's strategies take trust from (app.study.controller
        #: `trust_source`; None: the filter); a latent source is keyed by participant code
        self.trust_source: dict[str, Any] | None = None

    @staticmethod
    def slot(p: ParticipantView) -> TrialSlot:
        return p.flow.trial_slot(p.state, p.assignment)

    async def current(self, p: ParticipantView) -> tuple[StudyTrial, Trial] | None:
        """The current page's study trial and the trial that stands for it now, or None."""
        slot = self.slot(p)

        def query(s: Session) -> tuple[StudyTrial, Trial] | None:
            st = study_repo.study_trial_at(s, p.id, position=p.state.position, index=slot.index)
            if st is None:
                return None
            trial = trials_repo.latest_trial_by_id(s, st.trial_id)
            if trial is None:
                raise LookupError(f"study trial {st.id} has no trial {st.trial_id}")
            return st, trial

        return await self.manager.read(query)

    def unplayed_practice(self, p: ParticipantView, trial: Trial) -> bool:
        """Whether ``trial`` is this page's practice game, expired without being played."""
        return self.slot(p).phase == "practice" and never_played(trial)

    async def ensure(self, p: ParticipantView) -> Trial:
        """The trial of the current trial page, created on first visit.

        A practice game that expired without ever being connected (the page opened, then left)
        was not played: it is replaced by a fresh one with the same seed, so it never counts
        toward the practice minimum (up to :data:`MAX_UNPLAYED_PRACTICE` times per game)."""
        found = await self.current(p)
        if found is not None:
            trial = found[1]
            if self.unplayed_practice(p, trial):
                hops = await self.manager.read(lambda s: replacements(s, trial))
                if hops < MAX_UNPLAYED_PRACTICE:
                    return await self._replace_unplayed(trial)
            return trial
        slot = self.slot(p)
        kwargs: dict[str, Any] = {
            "seed": slot.seed,
            "settings": game_settings(self.protocol, slot.phase),
            "session_id": p.session_id,
            "kind": slot.phase,
            "label": f"{p.code[:8]}:{slot.phase}:{slot.condition or 'practice'}:{slot.index}",
            "on_disconnect": self.protocol.on_disconnect.of(slot.phase).stored(),
        }
        strategy = None
        if slot.phase == "practice":
            kwargs["autonomy"] = dict(p.assignment.practice_autonomy)
            self.manager.warm_compute()  # grounding fits the practice when it is over
        else:
            assert slot.condition is not None
            strategy = self.protocol.condition(slot.condition).strategy
            # the trial's creation time, written to its record: the gap since the previous
            # trial is read from the same timestamps offline
            created = utcnow()
            kwargs["created_at"] = created
            config = await self.main_config(p, slot.condition, slot.index, strategy, created)
            loop = study_controller.build_loop(config)
            kwargs["autonomy"] = {r: d.autonomy for r, d in loop.start.items()}
            if strategy != "baseline":  # repair from the first tick (initial windows)
                kwargs["repair"] = {r: sorted(d.repair) for r, d in loop.start.items()}
            kwargs["controller"] = study_controller.NAME
            kwargs["controller_config"] = config
        room = await self.manager.trials.create_trial(**kwargs)

        def link() -> None:
            with self.manager.sessions.begin() as s:
                study_repo.insert_study_trial(
                    s,
                    p.id,
                    trial_id=room.trial_id,
                    phase=slot.phase,
                    position=p.state.position,
                    index=slot.index,
                    condition=slot.condition,
                    strategy=strategy,
                    block=slot.block,
                    seed=slot.seed,
                    at=utcnow(),
                )
                study_repo.touch_participant(s, p.id, at=utcnow())

        await self.manager.writer.run_sync(link)
        found = await self.current(p)
        assert found is not None
        return found[1]

    async def _replace_unplayed(self, trial: Trial) -> Trial:
        def insert() -> Trial:
            fields = trials_repo.trial_fields(trial)
            return self.manager.insert_trial(fields, replaces_id=trial.id)

        new = await self.manager.writer.run_sync(insert)
        self.manager.make_room(new)
        return new

    async def main_config(
        self,
        p: ParticipantView,
        condition: str,
        index: int,
        strategy: str,
        at: datetime | None = None,
    ) -> dict[str, Any]:
        """The study controller's configuration of the participant's main-phase trial (`at`:
        the trial's ``created_at``, from which the trust-dynamics model takes the real time
        since the previous trial)."""
        grounding = p.grounding or {}
        theta = grounding.get("theta") or dict(self.protocol.trust.theta_pop)
        reported = p.reported_trust or dict.fromkeys(ROBOTS, 0.5)
        ts, probe = self.protocol.trust, self.protocol.trust_probe
        reanchor = probe if (ts.probe_observation and probe.enabled) else None
        at = at if ts.trust_model == DYNAMICS else None  # only this model uses the time
        state = await self.manager.read(
            lambda s: carry_over(s, p.id, condition, index, reanchor, ts.probe_sd, at)
        )
        source = self.trust_source if strategy != "baseline" else None
        if source is not None and source.get("kind") == "latent":
            source = {"kind": "latent", "key": p.code}
        dynamics = None
        if ts.trust_model == DYNAMICS:  # the participant's grounded parameters
            dynamics = grounding.get("dynamics") or ts.dynamics_population().to_dict()
        return study_controller.controller_config(
            dynamics=dynamics,
            trust_source=source,
            strategy=strategy,
            theta=theta,
            reported=reported,
            trust=self.protocol.trust,
            autonomy=self.protocol.autonomy_for(condition),
            state=state,
            trial=f"{condition}{index}",
        )


def _seconds(later: datetime | None, earlier: datetime | None) -> float | None:
    if later is None or earlier is None:
        return None
    return max((aware(later) - aware(earlier)).total_seconds(), 0.0)


def report_time(s: Session, participant_id: int) -> datetime | None:
    """When the participant's report after practice was given: the end of their last
    practice trial (None: not known)."""
    practice = study_repo.study_trials(s, participant_id, phase="practice")
    for st in reversed(practice):
        trial = trials_repo.latest_trial_by_id(s, st.trial_id)
        if trial is not None and trial.ended_at is not None:
            return trial.ended_at
    return None


def carry_over(
    s: Session,
    participant_id: int,
    condition: str,
    index: int,
    probe: Any = None,
    probe_sd: float = 0.15,
    at: datetime | None = None,
) -> LoopState:
    """The state the condition's previous trial ended with (empty for its first trial).

    With `probe` (the protocol's trust probe, when `trust.probe_observation` is on) the probe
    answered after that trial re-anchors the carried posterior (app.trust.priors.probe_update).
    With `at` (the new trial's ``created_at``) the real time since the previous trial's
    ``ended_at`` (``gap``) and since the report after practice (``report_gap``), from the
    trial records: the trust-dynamics model relaxes trust over it.
    """
    report_gap = _seconds(at, report_time(s, participant_id)) if at is not None else None
    if index <= 1:
        return LoopState(report_gap=report_gap)
    prev = study_repo.condition_trial(s, participant_id, condition=condition, index=index - 1)
    trial = trials_repo.latest_trial_by_id(s, prev.trial_id) if prev is not None else None
    if trial is None:
        return LoopState(trials=index - 1, report_gap=report_gap)
    gap = _seconds(at, trial.ended_at) if at is not None else None
    posterior: dict[str, list[float]] = {}
    detector: dict[str, dict[str, Any]] = {}
    dynamics: dict[str, dict[str, Any]] = {}  # trust-dynamics: the filter's whole state
    reports: dict[str, float] = {}
    trials = index - 1
    for robot in ROBOTS:
        w = trials_repo.last_window(s, trial.id, robot)
        if w is None:
            continue
        posterior[robot] = [float(x) for x in w.posterior]
        data = w.data or {}
        detector[robot] = dict(data.get("carry") or {})
        trials = int(data.get("trials_in_condition", trials))
        if data.get("dynamics_state"):
            dynamics[robot] = dict(data["dynamics_state"])
    if probe is not None and len(posterior) == len(ROBOTS):
        answers = study_repo.answers_after_trial(
            s, participant_id, kind=PageKind.TRUST_PROBE.value, condition=condition, trial=index - 1
        )
        for robot in ROBOTS:
            if robot.lower() in answers:
                y = scaled(answers[robot.lower()], probe.min, probe.max)
                posterior[robot] = probe_update(posterior[robot], y, probe_sd).tolist()
                reports[robot] = y  # trust-dynamics reads the probe as a report
    return LoopState(
        trials=trials,
        posterior=posterior if len(posterior) == len(ROBOTS) else None,
        detector=detector,
        dynamics=dynamics if len(dynamics) == len(ROBOTS) else None,
        reports=reports or None,
        gap=gap,
        report_gap=report_gap,
    )


def trial_closed(trial: Trial) -> bool:
    return trial.status in trials_repo.CLOSED_STATUSES


#: replacements of one never-connected practice game at most (below the chain's bound); past it
#: an unplayed game counts as played, so a page left open and closed forever cannot grow rows
MAX_UNPLAYED_PRACTICE = trials_repo.MAX_REPLACEMENTS // 2


def never_played(trial: Trial) -> bool:
    """Expired (invalid) without its participant ever connecting."""
    return trial.status == str(TrialStatus.INVALID) and trial.started_at is None


def replacements(s: Session, trial: Trial) -> int:
    """How many trials ``trial`` replaced, one after the other."""
    hops = 0
    while trial.replaces_id is not None and hops <= trials_repo.MAX_REPLACEMENTS:
        prev = trials_repo.trial(s, trial.replaces_id)
        if prev is None:
            break
        trial, hops = prev, hops + 1
    return hops


__all__ = ["StudyTrials", "carry_over", "never_played", "trial_closed"]
