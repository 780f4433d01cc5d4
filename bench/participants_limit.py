"""The Monte Carlo error of the ``participants`` generator's limit (app.validity.limits_participants):
its RMSE, 80 % cover and smallest effective sample size on one cell's data (the cell
``sartrust validate --generators participants --commands N --participants P`` scores, seed 0),
for each pool seed and size given.

Run: .venv/bin/python bench/participants_limit.py --commands 25 --pool 1000 --replicas 16 --seeds 0,1
"""

from __future__ import annotations

import argparse
import time

from app.validity.limits_participants import POOL, REPLICAS, ParticipantsOracle
from app.validity.metrics import score
from app.validity.validation import CellSpec, cell_data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--commands", type=float, default=25.0)
    ap.add_argument("--participants", type=int, default=12)
    ap.add_argument("--pool", type=int, default=POOL)
    ap.add_argument("--replicas", type=int, default=REPLICAS)
    ap.add_argument("--seeds", default="0,1", help="pool seeds (the table's is the cell's seed)")
    args = ap.parse_args()
    spec = CellSpec("participants", args.commands, participants=args.participants)
    data = cell_data(spec)
    for seed in (int(s) for s in args.seeds.split(",")):
        started = time.perf_counter()
        oracle = ParticipantsOracle(data.tempo, n=args.pool, seed=seed, replicas=args.replicas)
        _ = oracle.pool
        pooled = time.perf_counter()
        est = [oracle.run(p) for p in data.people]
        row = score("participants", args.commands, "limit", data.people, est)
        print(
            f"commands {args.commands:g} pool {args.pool} x {args.replicas} seed {seed}: "
            f"RMSE {row.rmse:.4f}, cover {row.cover80:.3f}, smallest ESS {oracle.min_ess:.1f}; "
            f"pool {pooled - started:.0f} s, replay {time.perf_counter() - pooled:.0f} s",
            flush=True,
        )


if __name__ == "__main__":
    main()
