"""Why trust-dynamics trails the constant 0.5 on ``participants``: the set point and the level.

One cell as ``sartrust validate --model trust-dynamics`` builds it (same seeds), the pilot's fit
once, then the filter under variants of the fitted parameters (the set point's prior and nodes,
a break between trials, a restart at the set point, an uncertain gain per outcome), the level
bias per trial, the reports against the latent trust, the message rates in practice and in the
main games, and the pilot's marginal likelihood against the gain spread. A diagnostic: the
variants are not the model (docs/validity.md, "The set point re-measured").

Run:  .venv/bin/python bench/setpoint.py [--generator participants] [--commands 22] [--participants 12]
"""

from __future__ import annotations

import functools
import sys
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from numpy.polynomial.hermite_e import hermegauss

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.constants import ROBOTS  # noqa: E402
from app.trust import dynamics as D  # noqa: E402
from app.trust.dynamics_fit import PersonData, person_tape, run_trial  # noqa: E402
from app.trust.events import HUMAN  # noqa: E402
from app.trust.outcomes import outcome_kind  # noqa: E402
from app.validity import validation as V  # noqa: E402
from app.validity.estimates import HALF_STEP, Estimates  # noqa: E402
from app.validity.metrics import score  # noqa: E402
from bench.cells import cell_parser  # noqa: E402

SPREAD = hermegauss(5)


@contextmanager
def gain_spread(s: float, multiplicative: bool) -> Iterator[None]:
    """Every outcome's gain uncertain: ``a (1 + s x)`` or ``tanh(atanh a + s x)``, x ~ N(0, 1)
    at 5 nodes (the kernels the filter and the fit's batch use, patched for the block)."""
    x, w = SPREAD
    w = w / w.sum()
    jk, jkt, cached = D.jump_kernel, D.jump_kernels_t, D._jump_kernel_t

    def move(a: np.ndarray | float, xi: float) -> np.ndarray:
        a = np.asarray(a, dtype=float)
        if multiplicative:
            return np.clip(a * (1 + s * xi), -0.99, 0.99)
        return np.tanh(np.arctanh(a) + s * xi)

    def kernel(gain: float, grid: np.ndarray = D.GRID) -> np.ndarray:
        return np.asarray(
            sum(wi * jk(float(move(gain, xi)), grid) for xi, wi in zip(x, w, strict=True))
        )

    def kernels_t(gains: np.ndarray, grid: np.ndarray = D.GRID) -> np.ndarray:
        return np.asarray(sum(wi * jkt(move(gains, xi), grid) for xi, wi in zip(x, w, strict=True)))

    if s > 0:
        D.jump_kernel = kernel
        D.jump_kernels_t = kernels_t
        D._jump_kernel_t = functools.lru_cache(maxsize=4096)(lambda g: kernel(g).T.copy())
    try:
        yield
    finally:
        D.jump_kernel, D.jump_kernels_t, D._jump_kernel_t = jk, jkt, cached


def run(
    params: D.DynamicsParams, p: V.SyntheticParticipant, between: float = 0.0, widen: float = 0.0
) -> Estimates:
    """The filter as the table runs it; ``between`` > 0: that many seconds of relaxation before
    each later trial; < 0: each later trial's trust restarted at the set point's law;
    ``widen`` > 0: the band of the posterior smoothed by a Gaussian of that sd."""
    filt = D.DynamicsFilter(params, ROBOTS, memory=30.0)
    out = Estimates()
    for k, trial in enumerate(p.trials):
        log = trial.log
        if k > 0 and between > 0:
            filt._do(D.Op("relax", value=between))
        if k > 0 and between < 0:
            c = filt.core
            g0 = np.exp(-((D.GRID[None, :] - c.b[:, None]) ** 2) / (2 * params.initial_sd**2))
            g0 /= g0.sum(axis=1, keepdims=True)
            assert c.alpha is not None
            c.alpha = [np.array(np.broadcast_to(g0, a.shape)) for a in c.alpha]
        filt.start_trial(log.trial, log.start, p.reported if k == 0 else None)

        def collect(t_k: float, results: list, tid: str = log.trial) -> None:
            for r in results:
                if widen > 0:
                    post = D.smoothing_matrix(widen) @ r.posterior
                    lo, hi = D.continuous_quantile(post, 0.1), D.continuous_quantile(post, 0.9)
                else:
                    lo, hi = r.band
                out.add(tid, t_k, r.robot, r.trust_level, lo + HALF_STEP, hi - HALF_STEP)

        run_trial(filt, log, 10.0, collect)
    return out


def rates(logs: list) -> dict[str, float]:
    c: Counter[str] = Counter()
    total = 0.0
    for log in logs:
        total += log.end - log.start
        c.update(k for e in log.events if (k := outcome_kind(e, HUMAN)))
        c.update(o.kind for o in log.outcomes)
        c["commands"] += sum(1 for e in log.events if e.sender == HUMAN)
    return {k: round(v / total * 60, 2) for k, v in sorted(c.items())}


def main() -> None:
    ap = cell_parser(__doc__, "participants", 22)
    a = ap.parse_args()
    spec = V.CellSpec(a.generator, a.commands, participants=a.participants, seed=a.seed)
    _, pilot, reported, people = V.cell_data(spec)
    params = V.DynamicsConfig().fit(pilot, reported)
    print("fitted:", {k: v for k, v in params.to_dict().items() if k != "theta"})

    def row(label: str, prm: D.DynamicsParams, between: float = 0.0, widen: float = 0.0) -> None:
        est = [run(prm, p, between, widen) for p in people]
        r = score(spec.generator, a.commands, label, people, est)
        print(f"{label:36s} RMSE {r.rmse:.3f}  80% cover {r.cover80:.0%}  corr {r.corr:.3f}")

    g = dict(params.gains)
    variants: list[tuple[str, Callable[[], None]]] = [
        ("as fitted", lambda: row("as fitted", params)),
        ("baseline_mean 0.5", lambda: row("baseline_mean 0.5", params.replace(baseline_mean=0.5))),
        ("baseline_sd 0.25", lambda: row("baseline_sd 0.25", params.replace(baseline_sd=0.25))),
        (
            "relax x3",
            lambda: row("relax time x 3", params.replace(relax_time=3 * params.relax_time)),
        ),
        (
            "diffusion x2",
            lambda: row("diffusion x 2", params.replace(diffusion=2 * params.diffusion)),
        ),
        ("break 60", lambda: row("60 s relaxation between trials", params, 60.0)),
        ("break 300", lambda: row("300 s relaxation between trials", params, 300.0)),
        ("restart", lambda: row("restart at the set point each trial", params, -1.0)),
        ("comply 0", lambda: row("comply gain 0", params.replace(gains={**g, "comply": 0.0}))),
        ("break 30", lambda: row("30 s relaxation between trials", params, 30.0)),
        ("bm 0.55", lambda: row("baseline_mean 0.55", params.replace(baseline_mean=0.55))),
        (
            "bm 0.55 break 30",
            lambda: row("baseline_mean 0.55, 30 s between", params.replace(baseline_mean=0.55), 30),
        ),
        (
            "bm 0.65 break 30",
            lambda: row("baseline_mean 0.65, 30 s between", params.replace(baseline_mean=0.65), 30),
        ),
        ("widen 0.05", lambda: row("band widened, sd 0.05", params, widen=0.05)),
        ("widen 0.1", lambda: row("band widened, sd 0.1", params, widen=0.1)),
    ]
    for _, f in variants:
        f()
    for n in (5, 9):
        old = D.BASE_NODES
        D.BASE_NODES = n
        try:
            row(f"{n} set-point nodes", params)
        finally:
            D.BASE_NODES = old
    for s in (0.5, 1.0):
        with gain_spread(s, multiplicative=True):
            row(f"gain spread a(1 + {s} x)", params)

    # the level: the estimate against the latent trust, per trial
    est = [run(params, p) for p in people]
    x, t, k = [], [], []
    for p, e in zip(people, est, strict=True):
        by = {tr.log.trial: (i, tr) for i, tr in enumerate(p.trials)}
        for i in range(len(e.level)):
            j, tr = by[e.trial[i]]
            x.append(e.level[i])
            t.append(tr.truth.at(e.time[i])[e.robot[i]])
            k.append(j)
    xa, ta, ka = np.array(x), np.array(t), np.array(k)
    print(f"estimate mean {xa.mean():.3f}, latent mean {ta.mean():.3f}")
    for j in range(spec.trials):
        m = ka == j
        print(f"  trial {j + 1}: bias {(xa[m] - ta[m]).mean():+.3f}")
    d = [
        v - tr.truth.at(tr.log.end)[r]
        for p in people
        for tr in p.trials
        for r, v in tr.probe.items()
    ]
    print(f"probe - latent at its trial's end: {np.mean(d):+.3f} (sd {np.std(d):.3f}, n {len(d)})")
    after = [v for p in people for v in p.reported.values()]
    start = [p.trials[0].truth.at(p.trials[0].log.start)[r] for p in people for r in p.reported]
    end = [p.trials[0].truth.at(p.trials[0].log.end)[r] for p in people for r in p.reported]
    print(
        f"report after practice {np.mean(after):.3f}; "
        f"trial 1 latent at start {np.mean(start):.3f}, at end {np.mean(end):.3f}"
    )
    # the pilot's reports against the model's predictive (in sample): a band calibrated on them
    inside, pit = [], []
    answers = np.arange(11) / 10
    for log in pilot:
        f = D.DynamicsFilter(params, ROBOTS, memory=30.0)
        f.start_trial(log.trial, log.start, None)
        run_trial(f, log, 10.0)
        for ri, robot in enumerate(ROBOTS):
            post = f.core.marginal(ri)
            pr = np.array([post @ D.report_likelihood(y, params.report_sd) for y in answers])
            cdf = np.cumsum(pr / pr.sum())
            k = round(reported[log.trial][robot] * 10)
            below = cdf[k - 1] if k > 0 else 0.0
            pit.append((below + cdf[k]) / 2)
            inside.append(below < 0.9 and cdf[k] > 0.1)
    print(
        f"pilot reports in the model's 80 % predictive interval: {np.mean(inside):.0%} "
        f"(PIT sd {np.std(pit):.3f}, uniform 0.289)"
    )
    print("per minute, pilot:", rates(pilot))
    print("per minute, main: ", rates([tr.log for p in people for tr in p.trials]))

    # would a fit choose a gain spread? the pilot's marginal likelihood at the fitted values
    people_data = [PersonData(log.trial, [log], [reported[log.trial]]) for log in pilot]
    tapes = [person_tape(params, pd, ROBOTS, window=10.0, memory=30.0) for pd in people_data]
    batch = D.TapeBatch(tapes, len(ROBOTS))
    for s in (0.0, 0.25, 0.5, 1.0):
        with gain_spread(s, multiplicative=False):
            print(f"pilot log evidence, gain spread atanh sd {s}: {batch.log_evidence(params):.1f}")


if __name__ == "__main__":
    main()
