"""The model registry: names, defaults, and `recommended` against the validity table."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from app.trust.registry import DEFAULT, DYNAMICS, MODELS, PAPER, RECOMMENDED, resolve
from app.trust.settings import FilterSettings

DOC = Path(__file__).resolve().parents[2] / "docs" / "validity.md"


def test_names_and_defaults():
    assert DEFAULT == PAPER == "li-zhang-2024"
    assert resolve(None) == PAPER and resolve("recommended") == RECOMMENDED
    assert resolve(DYNAMICS) == DYNAMICS
    with pytest.raises(ValueError, match="unknown trust model"):
        resolve("nope")
    assert FilterSettings().trust_model == PAPER
    assert FilterSettings.model_validate({"model": "recommended"}).trust_model == RECOMMENDED


def test_a_study_protocol_runs_the_papers_model_by_default_and_trust_dynamics_when_named():
    from pydantic import ValidationError

    from app.study.protocol import default_protocol
    from app.study.protocol.trust import TrustModelSettings

    assert TrustModelSettings().trust_model == PAPER
    assert default_protocol().trust.trust_model == PAPER
    live = TrustModelSettings.model_validate({"model": DYNAMICS})
    assert live.trust_model == DYNAMICS
    assert TrustModelSettings.model_validate({"model": "recommended"}).trust_model == RECOMMENDED
    # the population: the defaults with theta_pop's baselines and timings, or a fit's params
    pop = live.dynamics_population()
    assert pop.theta["baseline_inquire"] == live.theta_pop["baseline_inquire"]
    fitted = pop.replace(relax_time=33.0).to_dict()
    named = TrustModelSettings.model_validate(
        {"model": DYNAMICS, "dynamics": {"params": fitted, "loglik": -1.0}}
    )
    assert named.dynamics_population().relax_time == 33.0
    with pytest.raises(ValidationError, match="risk: mean"):
        TrustModelSettings.model_validate({"model": DYNAMICS, "risk": "cvar:0.2"})
    with pytest.raises(ValidationError, match="trust-dynamics parameters"):
        TrustModelSettings.model_validate({"model": DYNAMICS, "dynamics": {"relax_time": -1}})
    with pytest.raises(ValidationError, match="dynamics_free: unknown"):
        TrustModelSettings.model_validate({"model": DYNAMICS, "dynamics_free": ["nope"]})


def _table_rows():
    rows = []
    for line in DOC.read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 4 and re.fullmatch(r"[\d.]+", cells[1] or "x"):
            try:
                rows.append((cells[0], float(cells[1]), cells[2], float(cells[3])))
            except ValueError:
                continue
    return rows


def test_recommended_is_the_best_model_on_the_validity_table():
    rows = [r for r in _table_rows() if r[2] in MODELS]
    cells = {
        (g, c)
        for g, c, _, _ in rows
        if g in ("participants", "renewal", "hawkes")
        and {m for gg, cc, m, _ in rows if (gg, cc) == (g, c)} == set(MODELS)
    }
    assert cells, "the validity table has no cell with every model's row"
    mean = {
        m: sum(x for g, c, mm, x in rows if mm == m and (g, c) in cells) / len(cells)
        for m in MODELS
    }
    assert min(mean, key=mean.__getitem__) == RECOMMENDED, mean
