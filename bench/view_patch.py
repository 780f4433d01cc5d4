"""CPU of the participant's view patch per room-tick, in process (no server, no database).

Steps ``--games`` games for ``--ticks`` ticks each with the load bench's random inputs (0.5/s
per game) and times only what the room does with the view after each step: the patch
(``Game.human_view_patch``) and the tick message's text (``TickEncoder.tick_text``), in thread
CPU time, each over all games at once. CPU time of a fixed amount of work is what a loaded
machine disturbs least; compare two versions by running this in each, in turn.

    .venv/bin/python bench/view_patch.py --games 60 --ticks 1500
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from app.game.engine import Game  # noqa: E402
from app.game.inputs import parse_participant_input  # noqa: E402
from app.game.scenario import generate_scenario  # noqa: E402
from app.game.settings import DEFAULT_SETTINGS  # noqa: E402
from app.live.rooms.encoding import TickEncoder  # noqa: E402
from bench.load_client import random_input  # noqa: E402


def run(games: int, ticks: int, rate: float = 0.5, seed: int = 0) -> dict[str, float]:
    s = DEFAULT_SETTINGS
    rng = random.Random(seed)
    trials = [Game(generate_scenario(i, s), s, {"R1": 0.9, "R2": 0.1}, i) for i in range(games)]
    encoders = [TickEncoder() for _ in trials]
    versions = [g.human_view_patch(None)[0] for g in trials]
    p_input = rate / s.tick_rate
    patch_cpu = text_cpu = 0.0
    room_ticks = 0
    thread_time = time.thread_time
    for _ in range(ticks):
        results = []
        for g in trials:
            inputs = []
            if g.outcome is None and rng.random() < p_input:
                inputs.append(parse_participant_input(random_input(rng)))
            results.append(g.step(inputs) if g.outcome is None else None)
        t0 = thread_time()
        patches = []
        for i, g in enumerate(trials):
            versions[i], _view, patch = g.human_view_patch(versions[i])
            patches.append(patch)
        t1 = thread_time()
        for enc, result, patch in zip(encoders, results, patches, strict=True):
            if result is not None:
                enc.tick_text(result.tick, result.time, patch)
        t2 = thread_time()
        patch_cpu += t1 - t0
        text_cpu += t2 - t1
        room_ticks += sum(r is not None for r in results)
    return {
        "room_ticks": room_ticks,
        "patch_us": 1e6 * patch_cpu / max(room_ticks, 1),
        "text_us": 1e6 * text_cpu / max(room_ticks, 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--games", type=int, default=60)
    parser.add_argument("--ticks", type=int, default=1500)
    args = parser.parse_args(argv)
    r = run(args.games, args.ticks)
    print(
        f"{r['room_ticks']} room-ticks: view patch {r['patch_us']:.2f} µs + tick text "
        f"{r['text_us']:.2f} µs = {r['patch_us'] + r['text_us']:.2f} µs CPU per room-tick"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
