"""The participant page of a trust-dynamics study says plainly which coefficients the practice
did not identify and that their population value is used (the grounding as the study stores it:
a real fit of a synthetic participant's practice)."""

from __future__ import annotations

import html
import json
import re

from app.study.grounding import ground
from app.study.protocol import TrustModelSettings
from app.study.theta_pop import practice_logs

from .test_studies import SMALL, _create, _enter

DYN = SMALL + "trust: {{model: trust-dynamics}}\n"


def _rows(page: str) -> dict[str, tuple[str, str]]:
    """parameter -> (status attribute, the row's text)."""
    out = {}
    for name, status, body in re.findall(
        r'<tr data-param="([^"]+)" data-status="([^"]+)">(.*?)</tr>', page, re.S
    ):
        out[name] = (status, html.unescape(re.sub(r"<[^>]+>", " ", body)))
    return out


def _grounding(settings: TrustModelSettings) -> dict:
    logs, trust = practice_logs(1, seed=3)
    reported = trust[logs[-1].trial]
    return ground(logs, reported, settings).to_dict()


def test_the_page_names_the_coefficients_not_identified_and_the_population_values(logged_in, query):
    assert _create(logged_in, DYN.format(name="dyn-a")).status_code == 303
    assert _enter(logged_in, "/study/dyn-a", "q0").status_code == 303
    ((code,),) = query("select code from study_participants where study = 'dyn-a'")
    settings = TrustModelSettings.model_validate({"model": "trust-dynamics"})
    g = _grounding(settings)
    assert g["model"] == "trust-dynamics" and g["fit"] is not None
    query("update study_participants set grounding = :g where code = :c", g=json.dumps(g), c=code)
    page = logged_in.get(f"/console/participants/{code}").text
    rows = _rows(page)
    fit = g["fit"]
    missing = [n for n in settings.dynamics_free if not fit["identified"][n]]
    # every fitted parameter's row says what it is; the ones the practice did not tell apart
    # are named in one plain sentence and marked in the table
    for name in settings.dynamics_free:
        status, text = rows[name]
        if fit["identified"][name]:
            assert status == "fit" and "fitted to this participant" in text
            assert f"{g['dynamics']['theta'][name]:.3f}" in text
            assert f"{fit['se'][name]:.3f}" in text
        else:
            assert status == "not identified"
            assert "not identified: population value used" in text
            assert fit["not_identified"][name] in text
            pop = settings.dynamics_population().theta[name]
            assert f"{pop:.3f}" in text  # the value used is the population's
    sentence = re.search(r"<span data-not-identified>(.*?)</span>", page, re.S)
    if missing:
        assert sentence is not None
        said = html.unescape(re.sub(r"<[^>]+>", "", sentence.group(1)))
        assert said.startswith("Not identified — the population value is used for")
        assert all(n in said for n in missing)
    else:
        assert sentence is None and "Every coefficient fitted" in page
    # a parameter never fitted per participant says so, not "fit"
    status, text = rows["relax_time"]
    assert status == "held" and "population value (not fitted per participant)" in text


def test_a_practice_too_short_to_fit_shows_every_value_as_the_population_one(logged_in, query):
    assert _create(logged_in, DYN.format(name="dyn-b")).status_code == 303
    assert _enter(logged_in, "/study/dyn-b", "q1").status_code == 303
    ((code,),) = query("select code from study_participants where study = 'dyn-b'")
    settings = TrustModelSettings.model_validate({"model": "trust-dynamics", "min_commands": 10**6})
    g = _grounding(settings)
    assert g["source"] == "theta_pop" and g["fit"] is None
    query("update study_participants set grounding = :g where code = :c", g=json.dumps(g), c=code)
    page = logged_in.get(f"/console/participants/{code}").text
    rows = _rows(page)
    assert rows and all(status != "fit" for status, _ in rows.values())
    assert "Not identified — the population value is used" in html.unescape(page)
    assert "fewer than 1000000" in html.unescape(page)
