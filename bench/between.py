"""Where trust-dynamics' band falls short on ``participants``: the level and the band per trial.

One cell as ``sartrust validate --model trust-dynamics`` builds it (same seeds), the pilot's fit
as the table fits it (the command weight chosen on the held-out reports), then the filter as
the table runs it (the gaps between trials from their timestamps), per trial of a person: the
level's bias against the latent trust, the RMSE and the 80 % band's cover; and, beside it, the
same fitted parameters without the start offset and without the gaps. A diagnostic: the
variants are not chosen by anything here (docs/validity.md, "The start and the time between
trials").

Run:  .venv/bin/python bench/between.py [--generator participants] [--commands 12] [--participants 12]
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.validity import validation as V  # noqa: E402
from app.validity.estimates import HALF_STEP  # noqa: E402
from app.validity.synthetic import SyntheticParticipant  # noqa: E402
from bench.cells import cell_parser  # noqa: E402


def untimed(p: SyntheticParticipant) -> SyntheticParticipant:
    """The participant with no real times: nothing happens between trials for the model."""
    trials = tuple(replace(t, log=replace(t.log, started_at=None, ended_at=None)) for t in p.trials)
    return replace(p, trials=trials, reported_at=None)


def per_trial(label: str, config: V.DynamicsConfig, params, people, n_trials: int) -> None:
    est = [config.run(params, p) for p in people]
    # per trial: (level − latent, the band's half-width, the latent inside the band)
    rows: dict[int, list[tuple[float, float, bool]]] = {k: [] for k in range(n_trials)}
    for p, e in zip(people, est, strict=True):
        by = {tr.log.trial: (i, tr) for i, tr in enumerate(p.trials)}
        for i in range(len(e.level)):
            j, tr = by[e.trial[i]]
            truth = tr.truth.at(e.time[i])[e.robot[i]]
            inside = e.lo[i] - HALF_STEP <= truth + 1e-12 and truth <= e.hi[i] + HALF_STEP + 1e-12
            rows[j].append((e.level[i] - truth, (e.hi[i] - e.lo[i]) / 2 + HALF_STEP, inside))
    cells = []
    for j in range(n_trials):
        d = np.array([r[0] for r in rows[j]])
        cover = np.mean([r[2] for r in rows[j]])
        cells.append(
            f"t{j + 1} bias {d.mean():+.3f} rmse {np.sqrt((d**2).mean()):.3f} cover {cover:.0%}"
        )
    every = np.array([r[0] for j in rows for r in rows[j]])
    cover = np.mean([r[2] for j in rows for r in rows[j]])
    half = np.mean([r[1] for j in rows for r in rows[j]])
    # an unbiased Gaussian error of this RMSE needs a half-width of 1.28 RMSE to cover 80 %
    print(
        f"{label:28s} all: bias {every.mean():+.3f} rmse {np.sqrt((every**2).mean()):.3f} "
        f"cover {cover:.0%} band half-width {half:.3f} (1.28 rmse "
        f"{1.2816 * np.sqrt((every**2).mean()):.3f}) | " + " | ".join(cells)
    )


def main() -> None:
    ap = cell_parser(__doc__, "participants", 12)
    a = ap.parse_args()
    spec = V.CellSpec(a.generator, a.commands, participants=a.participants, seed=a.seed)
    _, pilot, reported, people = V.cell_data(spec)
    config = V.DynamicsConfig()
    params = config.fit(pilot, reported)
    d = params.to_dict()
    print("fitted:", {k: v for k, v in d.items() if k not in ("theta", "model")})
    print("theta:", d["theta"])
    per_trial("as fitted", config, params, people, spec.trials)
    per_trial("no gaps", config, params, [untimed(p) for p in people], spec.trials)
    per_trial("initial_offset 0", config, params.replace(initial_offset=0.0), people, spec.trials)


if __name__ == "__main__":
    main()
