"""The model registry: names, defaults, and `recommended` (a pilot's choice) against the
validity table."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from app.trust.registry import DEFAULT, DYNAMICS, MODELS, PAPER, resolve
from app.trust.settings import FilterSettings

DOC = Path(__file__).resolve().parents[2] / "docs" / "validity.md"


def test_names_and_defaults():
    assert DEFAULT == PAPER == "li-zhang-2024"
    assert resolve(None) == PAPER and resolve(DYNAMICS) == DYNAMICS
    # recommended is what a pilot chose (app.trust.selection), never a fixed name
    assert resolve("recommended", PAPER) == PAPER and resolve("recommended", DYNAMICS) == DYNAMICS
    with pytest.raises(ValueError, match="chosen on a pilot"):
        resolve("recommended")
    with pytest.raises(ValueError, match="unknown trust model"):
        resolve("nope")
    with pytest.raises(ValueError, match="unknown trust model"):
        resolve("recommended", "nope")
    assert FilterSettings().trust_model == PAPER
    choice = {"model": DYNAMICS, "reason": "held-out report RMSE ..."}
    named = FilterSettings.model_validate({"model": "recommended", "model_choice": choice})
    assert named.trust_model == DYNAMICS and named.model_choice == choice
    whole_fit = {"theta": {}, "model_choice": {"model": PAPER}}  # a fit's whole JSON
    named = FilterSettings.model_validate({"model": "recommended", "model_choice": whole_fit})
    assert named.trust_model == PAPER and named.model_choice == {"model": PAPER}
    with pytest.raises(ValueError, match="chosen on a pilot"):
        FilterSettings.model_validate({"model": "recommended"})


def test_a_study_protocol_runs_the_papers_model_by_default_and_trust_dynamics_when_named():
    from pydantic import ValidationError

    from app.study.protocol import default_protocol
    from app.study.protocol.trust import TrustModelSettings

    assert TrustModelSettings().trust_model == PAPER
    assert default_protocol().trust.trust_model == PAPER
    live = TrustModelSettings.model_validate({"model": DYNAMICS})
    assert live.trust_model == DYNAMICS
    chosen = {"model": "recommended", "model_choice": {"model": DYNAMICS}}
    assert TrustModelSettings.model_validate(chosen).trust_model == DYNAMICS
    assert TrustModelSettings.model_validate(chosen).filter_settings().trust_model == DYNAMICS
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


def _table_rows(section: str | None = None):
    text = DOC.read_text(encoding="utf-8")
    if section is not None:  # the rows between <!-- section:begin --> and <!-- section:end -->
        text = text.split(f"<!-- {section}:begin -->", 1)[1].split(f"<!-- {section}:end -->")[0]
    rows = []
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 4 and re.fullmatch(r"[\d.]+", cells[1] or "x"):
            try:
                rows.append((cells[0], float(cells[1]), cells[2], float(cells[3])))
            except ValueError:
                continue
    return rows


def test_the_recommended_row_of_the_validity_table_is_the_model_it_chose():
    """Each cell's `recommended (NAME)` row is that model's row: the same RMSE."""
    rows = _table_rows("validity-models")
    chosen = [(g, c, m, x) for g, c, m, x in rows if m.startswith("recommended (")]
    assert chosen, "the validity table has no recommended row"
    for g, c, m, x in chosen:
        name = m[len("recommended (") : -1]
        assert name in MODELS, m
        assert [xx for gg, cc, mm, xx in rows if (gg, cc, mm) == (g, c, name)] == [x], (g, c, m)
