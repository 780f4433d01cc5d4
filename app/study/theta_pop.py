"""Derive the default protocol's population theta (`trust.theta_pop`) from practice play.

    python -m app.study.theta_pop --participants 20 --seed 1 [--out DIR] [--protocol FILE]

plays the practice phase of `--participants` synthetic participants (`app.participants`, with
the protocol's `participants` settings and game): each plays the number of practice trials it
chooses, with the robots at the protocol's practice autonomies (0.9 / 0.1, which robot gets
which alternating), then answers the trust survey from its latent trust, as in a study. It fits
the pooled practice of all of them with their reported trust (answer / 10, the same for each of
a participant's practice trials) by maximum likelihood — `sartrust fit` on the same files gives
the same numbers — prints the fit's JSON, and with `--out` writes the SPEC §6 files
(`DIR/events.csv`, `DIR/trials.csv`, `DIR/trust.csv` with `trial,receiver,trust`):

    sartrust fit DIR/events.csv --trials DIR/trials.csv --trust DIR/trust.csv

The default protocol's `theta_pop` is this command's `theta` rounded to 3 decimals
(`tests/study/test_theta_pop.py` checks it). A researcher replaces it with a pilot's fit the
same way: export the pilot participants' practice events, trials and reported trust in these
formats, run `sartrust fit`, and copy its `theta` into the protocol's `trust.theta_pop`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.constants import ROBOTS

if TYPE_CHECKING:
    from app.study.protocol import Protocol
    from app.trust.design import TrialLog


def practice_logs(
    n_participants: int, seed: int = 1, protocol: Protocol | None = None
) -> tuple[list[TrialLog], dict[str, dict[str, float]]]:
    """(trial logs, reported trust per trial) of `n_participants` synthetic practice phases."""
    from app.autonomy.seen import seen_outcomes
    from app.game.engine import Game
    from app.game.scenario import generate_scenario
    from app.participants import SyntheticParticipant
    from app.participants.traits import participant_seed
    from app.study.protocol import default_protocol
    from app.trust.design import TrialLog

    protocol = protocol or default_protocol()
    settings = protocol.game
    high, low = protocol.practice.autonomies
    survey = protocol.surveys.trust
    logs: list[TrialLog] = []
    trust: dict[str, dict[str, float]] = {}
    for i in range(n_participants):
        pseed = participant_seed(seed, i)
        person = SyntheticParticipant(pseed, protocol.participants)
        autonomy = {"R1": high, "R2": low} if i % 2 == 0 else {"R1": low, "R2": high}
        played: list[str] = []
        for k in range(person.traits.practice_trials):
            scenario_seed = pseed + 7919 * (k + 1)
            game = Game(
                generate_scenario(scenario_seed, settings), settings, autonomy, scenario_seed
            )
            player = person.start_trial(None, memory=protocol.trust.memory)
            while game.outcome is None:
                game.step(player.decide(game.human_view()))
            player.decide(game.human_view())  # the outcome
            person.end_trial(player)
            tid = f"p{i + 1}t{k + 1}"
            seen = seen_outcomes(((e.time, e.kind, e.actor, e.data) for e in game.game_log), ROBOTS)
            logs.append(
                TrialLog(tid, 0.0, game.outcome.time, tuple(game.relational_log), tuple(seen))
            )
            played.append(tid)
        answers = person.trust_ratings(survey.min, survey.max)
        reported = {r: (answers[r] - survey.min) / (survey.max - survey.min) for r in ROBOTS}
        for tid in played:
            trust[tid] = reported
    return logs, trust


def fit_theta_pop(n_participants: int = 20, seed: int = 1, protocol: Any = None) -> dict[str, Any]:
    """The fit's JSON (theta, se, ...) of `practice_logs`' trials."""
    from app.trust.grounding import fit_trials

    logs, trust = practice_logs(n_participants, seed, protocol)
    return fit_trials(logs, trust, robots=ROBOTS).to_dict()


def fit_dynamics_pop(
    n_participants: int = 20, seed: int = 1, protocol: Any = None
) -> dict[str, Any]:
    """The trust-dynamics fit's JSON of the same practice: each participant one person (their
    practice trials in order, the survey after the last read as a report of it), the outcomes
    their view showed from the games' events (app.autonomy.seen)."""
    from app.trust.dynamics_fit import PersonData, fit_dynamics

    logs, trust = practice_logs(n_participants, seed, protocol)
    by: dict[str, list[TrialLog]] = {}
    for log in logs:
        by.setdefault(log.trial.split("t")[0], []).append(log)
    people = [
        PersonData(pid, trials, [None] * (len(trials) - 1) + [trust[trials[-1].trial]])
        for pid, trials in by.items()
    ]
    window = memory = None
    if protocol is not None:
        window, memory = protocol.trust.window, protocol.trust.memory
    return fit_dynamics(people, ROBOTS, window=window or 10.0, memory=memory or 30.0).to_dict()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.study.theta_pop", description=__doc__)
    parser.add_argument("--participants", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--protocol", default=None, help="protocol (default: the default one)")
    parser.add_argument("--out", type=Path, default=None, help="write the CSV files here")
    parser.add_argument(
        "--model",
        default=None,
        help="trust-dynamics: print that model's pooled fit (its params are a protocol's "
        "trust.dynamics) instead of the paper's",
    )
    args = parser.parse_args(argv)
    if args.model is not None:
        from app.study.protocol import load_protocol as _load
        from app.trust.registry import DYNAMICS, resolve

        if resolve(args.model) != DYNAMICS:
            parser.error(f"--model: only {DYNAMICS} (the paper's is the default)")
        out = fit_dynamics_pop(args.participants, args.seed, _load(args.protocol))
        json.dump(out, sys.stdout, indent=2)
        print()
        return 0
    from app.study.protocol import load_protocol
    from app.trust.grounding import fit_trials
    from app.trust.io import write_logs

    protocol = load_protocol(args.protocol)
    logs, trust = practice_logs(args.participants, args.seed, protocol)
    if args.out is not None:
        write_logs(args.out, logs, trust)
    result = fit_trials(logs, trust, robots=ROBOTS)
    json.dump(result.to_dict(), sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
