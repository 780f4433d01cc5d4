"""Models of the per-game outcomes that fit the design: GEE with the participant as cluster.

Each main-phase game with an outcome is one observation; a participant's games are correlated,
so every model is a generalized estimating equation (``statsmodels`` GEE, exchangeable working
correlation, robust "sandwich" standard errors) with the participant as the cluster:

    outcome ~ condition + period + game + order

- condition: one indicator per condition but the first (the reference);
- period: the condition block's place in the participant's order (1, 2, ...), one indicator
  per period but the first;
- game: the game's number within its condition block (1..n), centred — practice within a block;
- order: the participant's order of conditions (a sequence group), one indicator per order but
  the first. In a crossover with two conditions this is the carry-over (condition × period)
  contrast.

Outcomes: success (Binomial, logit link: the condition effect is an odds ratio), duration of
successful games (s), commands per game, and commands per minute of game (Gaussian, identity:
the effect is a difference of means). A term that the data cannot separate (one order only:
period is condition, order is constant) is left out with a note; so is a model whose outcome
does not vary or that does not converge — never a NaN.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.analysis.stats import TestResult


@dataclass(frozen=True)
class Game:
    participant: str
    condition: str
    block: int | None  # 0-based place of the condition in the participant's order
    index: int  # 1-based number within its condition
    success: bool
    duration: float | None
    commands: int


OUTCOMES = ("success_rate", "duration", "commands", "commands_per_minute")


def outcome(measure: str, g: Game) -> float | None:
    """The per-game value of `measure` (None: the game does not count for it)."""
    if measure == "success_rate":
        return 1.0 if g.success else 0.0
    if measure == "duration":
        return g.duration if g.success else None
    if measure == "commands":
        return float(g.commands)
    if measure == "commands_per_minute":
        if g.duration is None or g.duration <= 0:
            return None
        return g.commands / (g.duration / 60.0)
    raise KeyError(measure)


def orders(games: Sequence[Game]) -> dict[str, tuple[str, ...]]:
    """Each participant's order of conditions (by block; by first game when blocks are not
    known)."""
    seen: dict[str, dict[str, float]] = {}
    for n, g in enumerate(games):
        place = float(g.block) if g.block is not None else 1e6 + n
        mine = seen.setdefault(g.participant, {})
        mine[g.condition] = min(mine.get(g.condition, place), place)
    return {p: tuple(sorted(c, key=lambda k: c[k])) for p, c in seen.items()}


@dataclass
class Design:
    """The model matrix of one outcome: named columns, rows, clusters; terms left out."""

    names: list[str]  # column names (const first)
    terms: list[tuple[str, int, str, str]]  # (term, column, label, condition) per tested column
    exog: np.ndarray
    endog: np.ndarray
    groups: np.ndarray
    participants: int
    dropped_terms: list[str]


def _rank(x: np.ndarray) -> int:
    return int(np.linalg.matrix_rank(x)) if x.size else 0


def design(
    measure: str, games: Sequence[Game], conditions: Sequence[str]
) -> tuple[Design | None, str]:
    """The design matrix of `measure` over `games`, or None and why not."""
    rows = [
        (g, v)
        for g in games
        if g.condition in conditions and (v := outcome(measure, g)) is not None
    ]
    if not rows:
        return None, "no game with a value"
    people = sorted({g.participant for g, _ in rows})
    if len(people) < 2:
        return None, f"{len(people)} participant(s) with games: no model"
    y = np.array([v for _, v in rows], dtype=float)
    if np.ptp(y) == 0:
        return None, f"every game has the value {y[0]:g} (no variance)"
    order_of = orders([g for g in games if g.condition in conditions])  # from every game
    sequences = sorted({order_of[p] for p in people})
    ref = conditions[0]
    cols: list[tuple[str, np.ndarray]] = [("const", np.ones(len(rows)))]
    terms: list[tuple[str, int, str, str]] = []
    dropped: list[str] = []

    def add(group: list[tuple[str, np.ndarray, str, str, str]], what: str) -> None:
        nonlocal cols
        if not group:
            return
        trial = cols + [(name, col) for name, col, *_ in group]
        x = np.column_stack([c for _, c in trial])
        if _rank(x) < x.shape[1]:
            dropped.append(what)
            return
        base = len(cols)
        cols = trial
        for k, (_, _, term, label, cond) in enumerate(group):
            terms.append((term, base + k, label, cond))

    add(
        [
            (f"condition[{c}]", np.array([1.0 if g.condition == c else 0.0 for g, _ in rows]),
             "condition", f"{c} vs {ref}", c)
            for c in conditions[1:]
            if any(g.condition == c for g, _ in rows)
        ],
        "condition (one condition only)",
    )  # fmt: skip
    blocks = sorted({g.block for g, _ in rows if g.block is not None})
    if len(blocks) > 1 and all(g.block is not None for g, _ in rows):
        add(
            [
                (f"period[{b + 1}]", np.array([1.0 if g.block == b else 0.0 for g, _ in rows]),
                 "period", f"period {b + 1} vs {blocks[0] + 1}", "")
                for b in blocks[1:]
            ],
            "period (not separable from condition: every participant had the same order)",
        )  # fmt: skip
    elif any(g.block is None for g, _ in rows):
        dropped.append("period (the games' blocks are not in the data)")
    index = np.array([float(g.index) for g, _ in rows])
    if np.ptp(index) > 0:
        add([("game", index - index.mean(), "game", "per game within a block", "")], "game")
    if len(sequences) > 1:
        add(
            [
                (f"order[{'>'.join(s)}]",
                 np.array([1.0 if order_of[g.participant] == s else 0.0 for g, _ in rows]),
                 "order", f"{' → '.join(s)} vs {' → '.join(sequences[0])}", "")
                for s in sequences[1:]
            ],
            "order",
        )  # fmt: skip
    else:
        dropped.append("order (every participant had the same order)")
    ids = {p: k for k, p in enumerate(people)}
    return (
        Design(
            names=[n for n, _ in cols],
            terms=terms,
            exog=np.column_stack([c for _, c in cols]),
            endog=y,
            groups=np.array([ids[g.participant] for g, _ in rows]),
            participants=len(people),
            dropped_terms=dropped,
        ),
        "",
    )


@dataclass(frozen=True)
class Fit:
    params: np.ndarray
    bse: np.ndarray  # robust standard errors
    z: np.ndarray
    p: np.ndarray
    ci: np.ndarray  # (columns, 2): the 95% Wald interval


def fit_gee(d: Design, *, binary: bool) -> Fit:
    """The GEE fit (``statsmodels``); any warning on the way (no convergence, a covariance
    that is not positive definite, perfect prediction) raised for the caller to report."""
    # the GEE's own modules, not statsmodels.api (which imports every model and data set)
    from statsmodels.genmod.cov_struct import Exchangeable
    from statsmodels.genmod.families import Binomial, Gaussian
    from statsmodels.genmod.generalized_estimating_equations import GEE

    family = Binomial() if binary else Gaussian()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = GEE(
            d.endog, d.exog, groups=d.groups, family=family, cov_struct=Exchangeable()
        )
        res = model.fit()
        return Fit(
            params=np.asarray(res.params),
            bse=np.asarray(res.bse),
            z=np.asarray(res.tvalues),
            p=np.asarray(res.pvalues),
            ci=np.asarray(res.conf_int()),
        )


def _means(measure: str, games: Sequence[Game], c: str) -> float | None:
    values = [v for g in games if g.condition == c and (v := outcome(measure, g)) is not None]
    return float(np.mean(values)) if values else None


def _exp(x: float) -> float:
    """exp(x), infinite where it overflows (an odds ratio under quasi-separation)."""
    return math.exp(x) if x < 709.0 else math.inf


def gee_tests(
    measure: str, games: Sequence[Game], conditions: Sequence[str]
) -> tuple[list[TestResult], list[str]]:
    """The GEE's tested terms for `measure` (condition first) and notes on what was left out."""
    binary = measure == "success_rate"
    ref = conditions[0] if conditions else ""
    base: dict[str, Any] = {"measure": measure, "test": "GEE"}
    d, why = design(measure, games, conditions) if len(conditions) >= 2 else (None, "")
    if len(conditions) < 2:
        why = "one condition only"
    if d is None:
        return [
            TestResult(
                **base, term="condition", condition_a=ref,
                condition_b=conditions[1] if len(conditions) > 1 else "", n=0,
                note=f"GEE not computed: {why}",
            )
        ], []  # fmt: skip
    notes = [f"GEE of {measure}: left out {t}." for t in d.dropped_terms]
    try:
        fit = fit_gee(d, binary=binary)
    except (Warning, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
        return [
            TestResult(
                **base, term="condition", condition_a=ref, condition_b=conditions[1],
                n=d.participants, note=f"GEE not computed: the model cannot be fitted ({reason})",
            )
        ], notes  # fmt: skip
    params, bse, z, p, ci = fit.params, fit.bse, fit.z, fit.p, fit.ci
    out: list[TestResult] = []
    games_n = len(d.endog)
    for term, col, label, cond in d.terms:
        numbers = (params[col], bse[col], z[col], p[col], ci[col, 0], ci[col, 1])
        fields: dict[str, Any] = {
            **base,
            "term": term,
            "condition_a": ref if term == "condition" else "",
            "condition_b": cond if term == "condition" else label,
            "n": d.participants,
        }
        if term == "condition":
            fields |= {
                "mean_a": _means(measure, games, ref),
                "mean_b": _means(measure, games, cond),
            }
        if not all(math.isfinite(float(v)) for v in numbers):
            out.append(TestResult(**fields, note=f"GEE {term}: no finite estimate"))
            continue
        coef, _, zv, pv, lo, hi = (float(v) for v in numbers)
        if binary:  # (near) separation gives huge log odds: their exp is infinite, not an error
            effect, lo, hi, name = _exp(coef), _exp(lo), _exp(hi), "odds ratio"
        else:
            effect, name = coef, "difference"
        out.append(
            TestResult(
                **fields, statistic=zv, p=pv, effect=effect, ci_low=lo, ci_high=hi,
                effect_name=name if term != "game" else f"{name} per game",
                note=f"{games_n} games of {d.participants} participants; {label}",
            )
        )  # fmt: skip
    return out, notes


__all__ = [
    "OUTCOMES",
    "Design",
    "Fit",
    "Game",
    "design",
    "fit_gee",
    "gee_tests",
    "orders",
    "outcome",
]
