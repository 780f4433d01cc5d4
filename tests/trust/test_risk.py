"""Risk measures on distributions with known answers, and their properties (SPEC §3)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.trust.risk import GRID, parse_risk, trust_level


def dist(**mass):
    p = np.zeros(11)
    for k, v in mass.items():
        p[int(k[1:])] = v
    return p


def test_point_mass_gives_its_point_for_every_measure():
    for k in range(11):
        p = np.eye(11)[k]
        for spec in ("mean", "meanvar:2", "var:0.05", "var:1", "cvar:0.01", "cvar:0.3", "cvar:1"):
            assert trust_level(p, spec) == pytest.approx(k / 10, abs=1e-15)


def test_uniform_grid():
    p = np.full(11, 1 / 11)
    assert trust_level(p, "mean") == pytest.approx(0.5)
    assert trust_level(p, "meanvar:1") == pytest.approx(0.5 - 0.1)
    assert trust_level(p, "meanvar:10") == 0.0  # clipped
    assert trust_level(p, "var:0.5") == 0.5  # F(0.4) = 5/11 < 0.5 <= F(0.5) = 6/11
    assert trust_level(p, "var:0.4545") == 0.4
    assert trust_level(p, "cvar:0.5") == pytest.approx(2.5 / 11)
    assert trust_level(p, "cvar:1") == pytest.approx(0.5)


def test_two_point_distribution():
    p = dist(p2=0.3, p9=0.7)
    assert trust_level(p, "mean") == pytest.approx(0.69)
    assert trust_level(p, "meanvar:1") == pytest.approx(0.69 - 0.3 * 0.7 * 0.7**2)
    assert trust_level(p, "var:0.3") == 0.2  # F(0.2) = 0.3 exactly (rounding tolerated)
    assert trust_level(p, "var:0.31") == 0.9
    assert trust_level(p, "cvar:0.3") == pytest.approx(0.2)
    assert trust_level(p, "cvar:0.5") == pytest.approx(2 * (0.2 * 0.3 + 0.9 * 0.2))


def quantile_integral_cvar(p, a):
    """(1/a) ∫_0^a Q(u) du, walking up the grid: an independent form of CVaR."""
    left, total = a, 0.0
    for g, m in zip(GRID, p, strict=True):
        take = min(m, left)
        total += g * take
        left -= take
        if left <= 1e-15:
            break
    return total / a


posteriors = st.lists(st.floats(0, 1), min_size=11, max_size=11).filter(lambda w: sum(w) > 1e-3)


@settings(max_examples=300, deadline=None)
@given(w=posteriors, a=st.floats(0.01, 1.0))
def test_cvar_and_var_properties(w, a):
    p = np.array(w) / sum(w)
    mean = trust_level(p, "mean")
    var = trust_level(p, f"var:{a!r}")
    cvar = trust_level(p, f"cvar:{a!r}")
    assert cvar == pytest.approx(quantile_integral_cvar(p, a), abs=1e-9)
    assert cvar <= var + 1e-12 and cvar <= mean + 1e-12
    assert trust_level(p, "cvar:1") == pytest.approx(mean, abs=1e-12)
    cdf = np.cumsum(p)
    k = round(var * 10)
    assert cdf[k] >= a - 1e-12 and (k == 0 or cdf[k - 1] < a - 1e-12)
    assert trust_level(p, "meanvar:0") == pytest.approx(mean)
    assert 0.0 <= trust_level(p, "meanvar:3") <= mean + 1e-12


def test_parse_errors():
    assert str(parse_risk("cvar:0.2")) == "cvar:0.2"
    for bad in ("median", "var", "var:0", "var:1.5", "cvar:x", "meanvar:-1", "mean:1"):
        with pytest.raises(ValueError):
            parse_risk(bad)
    with pytest.raises(ValueError):
        trust_level(np.full(11, 0.2), "mean")  # does not sum to 1
