"""Benchmark: game-engine trial-ticks per second (a live server at 10 Hz needs 5,000 for 500
rooms; the goal is 50,000).

Each trial replays the timed inputs a scripted human produced for it (recorded once, outside
the timing), so only the engine is measured. Reported, as medians over repeats:

- one trial stepped to its outcome;
- 500 trials stepped together, one tick of every trial in turn (a server's tick loop);
- for reference, in the same run: one trial that also builds `human_view()` every tick (what a
  server sends), and the ratios of everything to the 50,000 goal.

    .venv/bin/python bench/engine.py [--repeats 5] [--trials 500]
"""

from __future__ import annotations

import argparse
import statistics
import time

from app.game.engine import Game
from app.game.headless import play_trial
from app.game.scenario import generate_scenario
from app.game.settings import DEFAULT_SETTINGS

GOAL = 50_000
AUTONOMY = {"R1": 0.9, "R2": 0.1}


def record(seeds: range) -> list[tuple[int, dict]]:
    recorded = []
    for seed in seeds:
        game, _ = play_trial(seed, AUTONOMY)
        recorded.append((seed, game.inputs_by_tick()))
    return recorded


def fresh(seed: int) -> Game:
    return Game(generate_scenario(seed, DEFAULT_SETTINGS), DEFAULT_SETTINGS, AUTONOMY, seed)


def one_trial(seed: int, inputs: dict, view: bool = False) -> float:
    game = fresh(seed)
    t0 = time.perf_counter()
    while game.outcome is None:
        game.step(inputs.get(game.tick + 1, ()))
        if view:
            game.human_view()
    return game.tick / (time.perf_counter() - t0)


def many_trials(recorded: list[tuple[int, dict]]) -> float:
    games = [(fresh(seed), inputs) for seed, inputs in recorded]
    ticks = 0
    t0 = time.perf_counter()
    live = games
    while live:
        still = []
        for game, inputs in live:
            game.step(inputs.get(game.tick + 1, ()))
            ticks += 1
            if game.outcome is None:
                still.append((game, inputs))
        live = still
    return ticks / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--trials", type=int, default=500)
    args = parser.parse_args()
    recorded = record(range(args.trials))
    seed, inputs = recorded[0]
    single = statistics.median(one_trial(seed, inputs) for _ in range(args.repeats))
    viewed = statistics.median(one_trial(seed, inputs, view=True) for _ in range(args.repeats))
    together = statistics.median(many_trials(recorded) for _ in range(args.repeats))
    print(f"engine trial-ticks/s, medians of {args.repeats} repeats (goal {GOAL:,}):")
    print(f"  one trial                     {single:12,.0f}   x{single / GOAL:.2f} goal")
    print(
        f"  {args.trials} trials together          {together:12,.0f}   x{together / GOAL:.2f} goal"
    )
    print(f"  one trial + human_view/tick   {viewed:12,.0f}   x{viewed / GOAL:.2f} goal")
    print(f"  engine alone vs with the view: x{single / viewed:.1f}")


if __name__ == "__main__":
    main()
