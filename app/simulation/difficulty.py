"""How hard a protocol's game is for the synthetic participants: success by autonomy.

    python -m app.simulation.difficulty [--protocol FILE] [--trials 60] [--seed 1000]
                                        [--autonomy 0.1,0.5,0.9]

plays `--trials` games at each autonomy level (both robots at that level, fixed: no filter, no
repair), each game by a fresh synthetic participant (`app.participants`, the protocol's
`participants` settings) on the protocol's game settings, scenario and participant seeded by
`seed + i` (the same games at every level), and prints per level the games, successes,
explosions (a failure by the gas) and the success rate as JSON. The default protocol is the
simulation one (study_protocols/li-zhang-2024-sim.yaml), whose game settings were chosen so
that Baseline SA trials succeed 70-85% of the time (docs/participants.md, "Difficulty").
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any


def play_one(protocol: Any, seed: int, autonomy: float) -> dict[str, Any]:
    """One game of a fresh synthetic participant at `autonomy` for both robots; its outcome."""
    from app.game.engine import Game
    from app.game.scenario import generate_scenario
    from app.participants import SyntheticParticipant

    settings = protocol.game
    person = SyntheticParticipant(seed, protocol.participants)
    player = person.start_trial("fixed", memory=protocol.trust.memory)
    game = Game(generate_scenario(seed, settings), settings, {"R1": autonomy, "R2": autonomy}, seed)
    while game.outcome is None:
        game.step(player.decide(game.human_view()))
    return game.outcome.to_dict()


def success_by_autonomy(
    protocol: Any, levels: Sequence[float], trials: int, seed: int
) -> dict[str, dict[str, Any]]:
    """Per level (as text): games, successes, explosions and the success rate."""
    out = {}
    for level in levels:
        outcomes = [play_one(protocol, seed + i, level) for i in range(trials)]
        wins = sum(1 for o in outcomes if o["result"] == "success")
        out[f"{level:g}"] = {
            "games": trials,
            "successes": wins,
            "explosions": sum(1 for o in outcomes if o["reason"] == "explosion"),
            "success_rate": round(wins / trials, 4),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    from app.simulation.cli import SIM_PROTOCOL
    from app.study.protocol import ProtocolError, load_protocol

    parser = argparse.ArgumentParser(prog="python -m app.simulation.difficulty")
    parser.add_argument("--protocol", default=str(SIM_PROTOCOL))
    parser.add_argument("--trials", type=int, default=60, help="games per autonomy level")
    parser.add_argument("--seed", type=int, default=1000, help="seed of the first game")
    parser.add_argument("--autonomy", default="0.1,0.5,0.9", help="levels, e.g. 0.1,0.5,0.9")
    args = parser.parse_args(argv)
    try:
        levels = [float(x) for x in args.autonomy.split(",") if x.strip()]
    except ValueError:
        levels = []
    if not levels or not all(0.0 <= x <= 1.0 for x in levels) or args.trials < 1:
        print("difficulty: --autonomy takes levels in [0, 1], --trials >= 1", file=sys.stderr)
        return 2
    try:
        protocol = load_protocol(args.protocol)
    except ProtocolError as exc:
        print(f"difficulty: {exc}", file=sys.stderr)
        return 2
    result = {
        "protocol": protocol.name,
        "trials": args.trials,
        "seed": args.seed,
        "by_autonomy": success_by_autonomy(protocol, levels, args.trials, args.seed),
    }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
