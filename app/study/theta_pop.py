"""Derive a population theta from practice play, as the default protocol's `theta_pop` was.

    python -m app.study.theta_pop --trials 20 --out DIR

plays `--trials` practice trials headless with the engine's scripted human (robots at the
practice autonomies 0.9 and 0.1, the human's latent trust 0.8 in the high robot and 0.3 in the
low one, reported as such), writes them in the SPEC §6 formats (`DIR/events.csv`,
`DIR/trials.csv`, `DIR/trust.csv`) and prints the JSON of the same fit `sartrust fit` runs:

    sartrust fit DIR/events.csv --trials DIR/trials.csv --trust DIR/trust.csv

A researcher replaces `theta_pop` with a pilot's fit the same way: export the pilot
participants' practice events, trials and reported trust (0-10 / 10) in these formats, run
`sartrust fit` on them, and copy its `theta` into the protocol's `trust.theta_pop`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HIGH_TRUST, LOW_TRUST = 0.8, 0.3


def practice_logs(n_trials: int, seed: int = 0):  # type: ignore[no-untyped-def]
    """(trial logs, reported trust per trial) of `n_trials` scripted practice trials."""
    from app.game.headless import play_trial
    from app.game.scripted_human import ScriptedHuman
    from app.trust.design import TrialLog

    logs, trust = [], {}
    for i in range(n_trials):
        s = seed + i
        high, low = ("R1", "R2") if i % 2 == 0 else ("R2", "R1")
        latent = {high: HIGH_TRUST, low: LOW_TRUST}
        human = ScriptedHuman(s, trust=latent)
        game, _ = play_trial(s, {high: 0.9, low: 0.1}, human=human)
        assert game.outcome is not None
        tid = f"practice{i + 1}"
        logs.append(TrialLog(tid, 0.0, game.outcome.time, tuple(game.relational_log)))
        trust[tid] = latent
    return logs, trust


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.study.theta_pop", description=__doc__)
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None, help="write the CSV files here")
    args = parser.parse_args(argv)
    from app.constants import ROBOTS
    from app.trust.grounding import fit_trials
    from app.trust.io import write_logs

    logs, trust = practice_logs(args.trials, args.seed)
    if args.out is not None:
        write_logs(args.out, logs, trust)
    result = fit_trials(logs, trust, robots=ROBOTS)
    json.dump(result.to_dict(), sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
