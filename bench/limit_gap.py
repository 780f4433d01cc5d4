"""Where trust-dynamics' gap to the limit comes from on ``renewal`` (or ``hawkes``): fit or form.

One cell as ``sartrust validate --model trust-dynamics`` builds it (same seeds). Rows, each
scored on all participants, on those without a drop and on those with one:

- the limit (the generator's exact posterior) and trust-dynamics as the table fits it;
- **oracle parameters** (``renewal`` only): the generator's own update where it maps onto the
  model's parameters — gains success / comply +0.03, failure / refuse −0.08, report and repair
  0; no relaxation (relax time 1e9 s), no diffusion; report sd 0.1; the start's law matched to
  the generator's (baseline 0.64, baseline sd 0.1, initial sd 0.15) — with the commands
  unweighted (w 0: outcomes and reports only) or at the fit's theta and weight; with the
  sudden-change rate the model holds (0.001 /s) or 0;
- **told the fault** (a bench-only cheat the limit does not have: the fault's failure applied
  as the generator's halving, gain −0.5, instead of the ordinary failure gain);
- the fitted parameters with only their gains, or only their relaxation and diffusion,
  replaced by the oracle's;
- ``refit``: the fit at each command weight (0, 0.3, 1) with more optimizer iterations
  (``--max-iter``); ``pilot``: the same on a larger pilot (``--pilot``, the cell's 40 and more
  from the same generator); ``cv``: whether the pilot's held-out reports (2 folds, as the
  weight's choice) prefer the model with its extensions or without (constant gains, Poisson).

``--grid N`` runs everything on an N-point trust grid (the model's module re-read with its
GRID replaced, for this process only): what the grid's linear splitting of each jump costs.

Run:  .venv/bin/python bench/limit_gap.py [--generator renewal] [--commands 25] \
          [--participants 12] [--grid 21] [--sections base,refit,cv,pilot] [--pilot 160] \
          [--max-iter 200]
"""

from __future__ import annotations

import importlib.util
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.cells import cell_parser  # noqa: E402 (imports nothing of app: the grid is patched first)


def _patch_grid(n: int) -> None:
    """Load app.trust.dynamics with an n-point GRID before anything imports it."""
    path = ROOT / "app" / "trust" / "dynamics.py"
    src = path.read_text()
    old = "GRID = np.linspace(0.0, 1.0, 21)"
    if old not in src:
        raise SystemExit("the model's GRID line changed: update bench/limit_gap.py")
    spec = importlib.util.spec_from_loader("app.trust.dynamics", loader=None, origin=str(path))
    assert spec is not None
    mod = importlib.util.module_from_spec(spec)
    mod.__file__ = str(path)
    sys.modules["app.trust.dynamics"] = mod
    exec(
        compile(src.replace(old, f"GRID = np.linspace(0.0, 1.0, {n})"), str(path), "exec"),
        mod.__dict__,
    )


def main() -> None:
    ap = cell_parser(__doc__, "renewal", 25)
    ap.add_argument("--grid", type=int, default=21)
    ap.add_argument("--pilot", type=int, default=160, help="pilot size of the `pilot` section")
    ap.add_argument("--max-iter", type=int, default=200, help="iterations of the refits")
    ap.add_argument(
        "--sections",
        default="base",
        help="comma-separated: base (the rows above), refit (pilot 40, w 0 / 0.3 / 1), "
        "cv (held-out reports: extensions or constant gains), pilot (a larger pilot)",
    )
    a = ap.parse_args()
    if a.grid != 21:
        _patch_grid(a.grid)

    import numpy as np

    from app.constants import ROBOTS
    from app.trust import dynamics as D
    from app.trust.dynamics_fit import run_trial
    from app.trust.outcomes import FAILURE
    from app.validity import validation as V
    from app.validity.estimates import HALF_STEP, Estimates
    from app.validity.metrics import score

    spec = V.CellSpec(a.generator, a.commands, participants=a.participants, seed=a.seed)
    tempo, pilot, reported, people = V.cell_data(spec)
    n_cmd = float(np.median([V.commands(t.log) for p in people for t in p.trials]))
    print(
        f"{a.generator} ~{a.commands:g} (median {n_cmd:g} commands/trial), "
        f"{a.participants} participants, grid {len(D.GRID)}, load {os.getloadavg()[0]:.1f}",
        flush=True,
    )
    groups = {
        "all": list(range(len(people))),
        "no drop": [i for i, p in enumerate(people) if p.drop_trial is None],
        "drop": [i for i, p in enumerate(people) if p.drop_trial is not None],
    }

    def row(label: str, est: list[Estimates]) -> float:
        parts = []
        for g, idx in groups.items():
            r = score(a.generator, n_cmd, label, [people[i] for i in idx], [est[i] for i in idx])
            parts.append(f"{g} {r.rmse:.3f} ({r.cover80:.0%})")
        print(f"{label:58s} " + "  ".join(parts), flush=True)
        return score(a.generator, n_cmd, label, people, est).rmse

    def run(params: D.DynamicsParams, p: object, told: bool = False) -> Estimates:
        filt = D.DynamicsFilter(params, ROBOTS, memory=30.0)
        out = Estimates()
        salient = D.jump_kernel(-0.5).T.copy()
        for k, trial in enumerate(p.trials):  # type: ignore[attr-defined]
            log = trial.log
            filt.start_trial(log.trial, log.start, p.reported if k == 0 else None)  # type: ignore[attr-defined]
            if told and trial.drop_at is not None:
                plain = filt.add_outcome

                def add_outcome(o: object, t_f: float = trial.drop_at, plain=plain) -> None:
                    if o.robot == "R1" and o.kind == FAILURE and abs(o.time - t_f) < 1e-9:  # type: ignore[attr-defined]
                        filt._check_time(o.time)  # type: ignore[attr-defined]
                        filt._advance(o.time)  # type: ignore[attr-defined]
                        filt._flush(0)
                        assert filt.core.alpha is not None
                        filt.core.alpha[0] = filt.core.alpha[0] @ salient
                        filt.core.seen[0] += 1
                    else:
                        plain(o)  # type: ignore[arg-type]

                filt.add_outcome = add_outcome  # type: ignore[method-assign]

            def collect(t_k: float, results: list, tid: str = log.trial) -> None:
                for r in results:
                    lo, hi = r.band
                    out.add(tid, t_k, r.robot, r.trust_level, lo + HALF_STEP, hi - HALF_STEP)

            run_trial(filt, log, 10.0, collect)
            filt.__dict__.pop("add_outcome", None)
        return out

    t0 = time.perf_counter()
    oracle = V.limit_method(a.generator, tempo, a.seed)
    limit = None
    if oracle is not None:
        limit = row("limit (exact posterior)", [oracle.run(p, 10.0) for p in people])
    print(f"  (limit {time.perf_counter() - t0:.0f} s)", flush=True)

    t0 = time.perf_counter()
    cfg = V.DynamicsConfig()
    fitted = cfg.fit(pilot, reported)
    print(f"  (fit {time.perf_counter() - t0:.0f} s)", flush=True)
    print("fitted:", {k: v for k, v in fitted.to_dict().items() if k != "theta"})
    print("fitted theta:", dict(fitted.theta))
    rm = row("trust-dynamics (as the table fits it)", [run(fitted, p) for p in people])
    if a.generator == "renewal":  # the halving is this generator's fault
        row("  the same, told the fault", [run(fitted, p, told=True) for p in people])
    row(
        "  the same at command weight 0",
        [run(fitted.replace(command_weight=0.0), p) for p in people],
    )

    if a.generator == "renewal":
        gains = {
            "success": 0.03,
            "comply": 0.03,
            "failure": -0.08,
            "refuse": -0.08,
            "report": 0.0,
            "repair": 0.0,
        }
        still = dict(relax_time=1e9, diffusion=0.0)
        start = dict(
            report_sd=0.1,
            baseline_mean=0.64,
            baseline_sd=0.1,
            initial_sd=0.15,
            experience=0.0,
            dispersion=None,
        )
        orc = fitted.replace(gains=gains, **still, **start)
        variants = [
            ("oracle, w 0, change 0.001", orc.replace(command_weight=0.0)),
            ("oracle, w 0, change 0", orc.replace(command_weight=0.0, change_rate=0.0)),
            ("oracle, fitted theta and w, change 0.001", orc),
            ("oracle, fitted theta, w 1, change 0.001", orc.replace(command_weight=1.0)),
        ]
        for label, prm in variants:
            row(label, [run(prm, p) for p in people])
            row(f"  {label}, told the fault", [run(prm, p, told=True) for p in people])
        row("fitted, gains -> oracle's", [run(fitted.replace(gains=gains), p) for p in people])
        row(
            "fitted, relaxation and diffusion -> none",
            [run(fitted.replace(**still), p) for p in people],
        )
        row(
            "fitted, gains, relaxation, diffusion -> oracle's",
            [run(fitted.replace(gains=gains, **still), p) for p in people],
        )

    from app.trust.dynamics_fit import (
        PersonData,
        fit_dynamics,
        free_parameters,
        kinds_seen,
        report_log_predictive,
    )

    sections = set(a.sections.split(","))
    if "refit" in sections and a.generator == "renewal":
        # the gains held at the generator's, constant (experience 0), the rest fitted at w 1:
        # its marginal likelihood beside the free fits' says whether the fit can prefer them
        from app.trust.dynamics_fit import _endogenous

        ppl = [PersonData(log.trial, [log], [reported[log.trial]]) for log in pilot]
        th = dict(D.DynamicsParams().theta)
        endo = _endogenous(ppl, ROBOTS, 30.0, "H")
        for n in ("baseline_inquire", "baseline_instruct", "inertia", "reciprocity", "command"):
            th[n] = float(endo[n])
        names = [f.name for f in free_parameters(D.DynamicsParams(), kinds_seen(ppl))]
        for lab, pop, keep in (
            ("gains held at the oracle's", D.DynamicsParams(theta=th, gains=gains), "gain_"),
            ("constant gains, free", D.DynamicsParams(theta=th), "-"),
        ):
            free_names = [
                n
                for n in names
                if not n.startswith(keep) and n not in ("experience", "experience_memory")
            ]
            f = fit_dynamics(
                ppl,
                ROBOTS,
                population=pop,
                standard_errors=False,
                max_iter=a.max_iter,
                free_names=free_names,
                command_weight=1.0,
            )
            row(f"refit, w 1, {lab} (log lik {f.loglik:.1f})", [run(f.params, p) for p in people])
    if "refit" in sections:
        for w in (0.0, 0.3, 1.0):
            t0 = time.perf_counter()
            ppl = [PersonData(log.trial, [log], [reported[log.trial]]) for log in pilot]
            f = fit_dynamics(
                ppl, ROBOTS, standard_errors=False, max_iter=a.max_iter, command_weight=w
            )
            lab = f"refit, w {w:g}, {a.max_iter} iterations (converged {f.converged}, {f.evaluations} evals)"
            row(lab, [run(f.params, p) for p in people])
            print(
                f"    {time.perf_counter() - t0:.0f} s; loglik {f.loglik:.1f}; gains "
                f"{ {k: round(v, 3) for k, v in f.params.gains.items()} }; relax "
                f"{f.params.relax_time:.0f}; diffusion {f.params.diffusion:.4f}; "
                f"experience {f.params.experience:.3f}",
                flush=True,
            )
    if "cv" in sections:
        # would the pilot's held-out reports (2 folds, as the weight's choice) pick the model
        # without its extensions (constant gains, Poisson commands) where it tracks better?
        ppl = [PersonData(log.trial, [log], [reported[log.trial]]) for log in pilot]
        names = [f.name for f in free_parameters(D.DynamicsParams(), kinds_seen(ppl))]
        plain = [n for n in names if n not in ("experience", "experience_memory", "dispersion")]
        for lab, free_names in (("extensions", names), ("constant gains, Poisson", plain)):
            for w in (0.3, 1.0):
                held = 0.0
                for k in range(2):
                    train = [q for i, q in enumerate(ppl) if i % 2 != k]
                    test = [q for i, q in enumerate(ppl) if i % 2 == k]
                    f = fit_dynamics(
                        train,
                        ROBOTS,
                        standard_errors=False,
                        max_iter=25,
                        free_names=free_names,
                        command_weight=w,
                    )
                    held += float(report_log_predictive(f.params, test, ROBOTS).sum())
                f = fit_dynamics(
                    ppl,
                    ROBOTS,
                    standard_errors=False,
                    max_iter=25,
                    free_names=free_names,
                    command_weight=w,
                )
                row(
                    f"{lab}, w {w:g} (held-out report log lik {held:.1f})",
                    [run(f.params, p) for p in people],
                )
    if "pilot" in sections:
        big = V.CellSpec(a.generator, a.commands, participants=1, seed=a.seed, pilot=a.pilot)
        _, pl, rep, _ = V.cell_data(big)  # the same tempo; the first 40 are the cell's pilot
        t0 = time.perf_counter()
        ppl = [PersonData(log.trial, [log], [rep[log.trial]]) for log in pl]
        for w in (0.0, 0.3, 1.0):
            f = fit_dynamics(
                ppl, ROBOTS, standard_errors=False, max_iter=a.max_iter, command_weight=w
            )
            row(f"refit on a pilot of {a.pilot}, w {w:g}", [run(f.params, p) for p in people])
            print(
                f"    {time.perf_counter() - t0:.0f} s; gains "
                f"{ {k: round(v, 3) for k, v in f.params.gains.items()} }",
                flush=True,
            )
    if limit is not None:
        print(f"gap of the table's fit: {rm - limit:+.3f}")


if __name__ == "__main__":
    main()
