"""One validity cell's trust-dynamics rows with the filter averaged over K parameter points of the
pilot fit's Laplace approximation (docs/validity.md, "Averaging over the pilot's uncertainty").

For the cell (seed 0, as ``sartrust validate`` draws it): the pilot's trust-dynamics fit at the
command weight its two-fold cross-validation chooses (``DynamicsConfig.weight_choice``, as
``--model recommended`` grounds it), the filter at the fit's point estimate (K = 1), then for
each K and draw seed the mixture (``DynamicsMixture`` over ``fit_laplace(...).draws(K, seed)``)
on the cell's participants; RMSE, 80 % cover and correlation against the latent trust. With
``--frozen`` also the mixture whose weights stay at 1/K (not updated by the person's data).

Run:  .venv/bin/python bench/parameter_points.py --generator participants --commands 12 \
          --participants 12 --points 8,16 --seeds 0,1
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.trust.dynamics import DynamicsMixture  # noqa: E402
from app.trust.dynamics_fit import PersonData, fit_laplace  # noqa: E402
from app.trust.settings import FilterSettings  # noqa: E402
from app.validity.generators import ROBOTS, commands  # noqa: E402
from app.validity.metrics import score  # noqa: E402
from app.validity.validation import CellSpec, DynamicsConfig, cell_data  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--generator", required=True)
    ap.add_argument("--commands", type=float, required=True)
    ap.add_argument("--participants", type=int, default=12)
    ap.add_argument("--points", default="8", help="comma-separated K (8)")
    ap.add_argument("--seeds", default="0,1", help="draw seeds (0,1)")
    ap.add_argument("--frozen", action="store_true", help="also the mixture at fixed weights")
    args = ap.parse_args()
    t0 = time.perf_counter()
    print(f"load average at the start {os.getloadavg()[0]:.1f}", flush=True)
    spec = CellSpec(args.generator, args.commands, participants=args.participants)
    data = cell_data(spec)
    cfg = DynamicsConfig(settings=FilterSettings())
    choice = cfg.weight_choice(data.pilot, data.reported)
    n = float(np.median([commands(t.log) for p in data.people for t in p.trials]))

    def row(label: str, points) -> None:
        est = [cfg.run(points, p) for p in data.people]
        r = score(args.generator, n, label, data.people, est)
        print(
            f"{args.generator} {n:g} commands, w {choice.weight:g}, {label}: RMSE {r.rmse:.4f} "
            f"cover {r.cover80:.3f} corr {r.corr:.3f}",
            flush=True,
        )

    row("K 1 (the fit's point estimate)", choice.fit.params)
    people = [PersonData(log.trial, [log], [data.reported[log.trial]]) for log in data.pilot]
    laplace = fit_laplace(people, choice.fit, ROBOTS)
    sds = np.sqrt(np.diag(laplace.cov))
    print(
        "Laplace sd (unconstrained scale): "
        + ", ".join(f"{f.name} {s:.3g}" for f, s in zip(laplace.free, sds, strict=True)),
        flush=True,
    )
    for k in (int(x) for x in args.points.split(",")):
        for seed in (int(x) for x in args.seeds.split(",")):
            points = tuple(laplace.draws(k, seed))
            row(f"K {k} seed {seed}", points)
            if args.frozen:
                original = DynamicsMixture.point_weights
                DynamicsMixture.point_weights = lambda self: np.exp(self.log_prior)  # type: ignore[method-assign]
                try:
                    row(f"K {k} seed {seed}, weights fixed at 1/K", points)
                finally:
                    DynamicsMixture.point_weights = original  # type: ignore[method-assign]
    print(
        f"{time.perf_counter() - t0:.0f} s; load average at the end {os.getloadavg()[0]:.1f}",
        flush=True,
    )


if __name__ == "__main__":
    main()
