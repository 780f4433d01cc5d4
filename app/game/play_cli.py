"""`sartrust play`: one headless trial with the scripted human, a JSON summary on stdout.

    sartrust play --seed N [--autonomy A1,A2] [--events-out FILE.csv] [--trust G1,G2]

The same seed and arguments print byte-identical output (and write an identical CSV).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from app.trust.events import EVENT_TYPES, count_commands

if TYPE_CHECKING:
    from app.game.engine import Game
    from app.game.scripted_human import ScriptedHuman


def _pair(what: str) -> Callable[[str], tuple[float, float]]:
    def parse(text: str) -> tuple[float, float]:
        parts = text.split(",")
        if len(parts) != 2:
            raise argparse.ArgumentTypeError(f"expected two levels, one per robot, got {text!r}")
        try:
            levels = tuple(float(p) for p in parts)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{what} levels must be numbers, got {text!r}"
            ) from None
        for level in levels:
            if not 0.0 <= level <= 1.0:
                raise argparse.ArgumentTypeError(f"{what} levels must be in [0, 1], got {level}")
        return levels[0], levels[1]

    return parse


def build_parser(command: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=f"sartrust {command}",
        description="Play one SAR trial headless with the scripted human and print a JSON summary.",
    )
    parser.add_argument("--seed", type=int, required=True, help="scenario, robot and human seed")
    parser.add_argument(
        "--autonomy",
        type=_pair("autonomy"),
        default=(0.9, 0.1),
        metavar="A1,A2",
        help="autonomy of R1 and R2 in [0, 1] (default 0.9,0.1, as in practice)",
    )
    parser.add_argument(
        "--events-out",
        metavar="FILE.csv",
        help="write the relational events as events.csv (trial,time,sender,receiver,type,weight)",
    )
    parser.add_argument(
        "--trust",
        type=_pair("trust"),
        metavar="G1,G2",
        help="constant latent trust of the scripted human in R1 and R2 (default: reactive trust)",
    )
    return parser


def summary(game: Game, human: ScriptedHuman) -> dict[str, Any]:
    """The JSON summary of a finished trial."""
    counts = Counter(e.type for e in game.relational_log)
    outcome = game.outcome
    if outcome is None:
        raise ValueError("the trial has not ended: no summary yet")
    return {
        "seed": game.seed,
        "autonomy": game.autonomy,
        "outcome": outcome.result,
        "reason": outcome.reason,
        "duration": outcome.time,
        "commands": count_commands(game.relational_log),
        "events": {kind: counts[kind] for kind in EVENT_TYPES},
        "trust": "reactive" if human.reactive is not None else human.trust_at(0.0),
        "gas_building": game.gas_building,
        "explosion_time": game.scenario.explosion_time,
    }


def write_events(path: str, game: Game, trial: int | str) -> None:
    from app.trust.design import TrialLog
    from app.trust.io import write_events as write_event_log

    end = game.time if game.outcome is None else game.outcome.time
    write_event_log(path, [TrialLog(str(trial), 0.0, end, tuple(game.relational_log))])


def run(args: argparse.Namespace) -> int:
    from app.game.headless import play_trial
    from app.game.scripted_human import ScriptedHuman

    a1, a2 = args.autonomy
    trust = None if args.trust is None else {"R1": args.trust[0], "R2": args.trust[1]}
    human = ScriptedHuman(args.seed, trust=trust)
    game, human = play_trial(args.seed, {"R1": a1, "R2": a2}, human=human)
    if args.events_out:
        try:
            write_events(args.events_out, game, trial=args.seed)
        except OSError as exc:
            print(f"sartrust play: cannot write {args.events_out}: {exc}", file=sys.stderr)
            return 1
    print(json.dumps(summary(game, human), sort_keys=True))
    return 0


__all__ = ["build_parser", "run", "summary", "write_events"]
