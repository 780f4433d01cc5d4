"""The report's models, effect sizes and multiplicity correction on the fixed data set of
``test_analyze``: every number against statsmodels or scipy computed independently here."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import statsmodels.api as sm
import statsmodels.formula.api as smf
from scipy import stats
from statsmodels.stats.multitest import multipletests
from statsmodels.stats.proportion import proportion_confint

from app.analysis import stats as analysis_stats
from app.cli import main
from app.study.protocol import ProtocolError, parse_protocol
from tests.analysis.test_analyze import FIRST, FLUENCY, GAMES, analyze, write_study


def games_frame() -> pd.DataFrame:
    rows = []
    for code in sorted(GAMES):
        first = FIRST[code]
        order = "b>t" if first == "baseline" else "t>b"
        for c, games in GAMES[code].items():
            for i, (ok, duration, commands) in enumerate(games, start=1):
                rows.append(
                    {
                        "participant": code,
                        "condition": c,
                        "period": 1 if c == first else 2,
                        "game": i,
                        "order": order,
                        "success": ok,
                        "duration": duration,
                        "commands": commands,
                        "cpm": commands / (duration / 60),
                    }
                )
    df = pd.DataFrame(rows)
    df["game_c"] = df["game"] - df["game"].mean()
    return df


@pytest.fixture(scope="module")
def fixed(tmp_path_factory) -> dict:
    """The analysis of the fixed data set (computed once for the module)."""
    return analyze(tmp_path_factory.mktemp("fixed"))


def gee_reference(df: pd.DataFrame, outcome: str, family) -> object:
    model = smf.gee(
        f"{outcome} ~ C(condition) + C(period) + game_c + C(order)",
        groups="participant",
        data=df,
        family=family,
        cov_struct=sm.cov_struct.Exchangeable(),
    )
    return model.fit()


def gee(results: dict, measure: str, term: str) -> dict:
    (t,) = [
        t for t in results["tests"] if t["measure"] == measure and t["test"] == "GEE"
        and t["term"] == term
    ]  # fmt: skip
    return t


def test_gee_of_success_per_game_equals_statsmodels_formula_fit(fixed: dict):
    results = fixed
    ref = gee_reference(games_frame(), "success", sm.families.Binomial())
    names = {
        "condition": "C(condition)[T.trust_preserved]",
        "period": "C(period)[T.2]",
        "game": "game_c",
        "order": "C(order)[T.t>b]",
    }
    ci = ref.conf_int()
    for term, name in names.items():
        got = gee(results, "success_rate", term)
        assert got["statistic"] == pytest.approx(ref.tvalues[name], rel=1e-6)
        assert got["p"] == pytest.approx(ref.pvalues[name], rel=1e-6)
        assert got["effect"] == pytest.approx(math.exp(ref.params[name]), rel=1e-6)
        assert got["ci_low"] == pytest.approx(math.exp(ci.loc[name, 0]), rel=1e-6)
        assert got["ci_high"] == pytest.approx(math.exp(ci.loc[name, 1]), rel=1e-6)
        assert got["n"] == 6
    cond = gee(results, "success_rate", "condition")
    assert cond["effect_name"] == "odds ratio"
    assert (cond["condition_a"], cond["condition_b"]) == ("baseline", "trust_preserved")


@pytest.mark.parametrize(
    ("measure", "column", "rows"),
    [("commands", "commands", None), ("commands_per_minute", "cpm", None),
     ("duration", "duration", "success")],
)  # fmt: skip
def test_gaussian_gees_equal_statsmodels(fixed: dict, measure, column, rows):
    results = fixed
    df = games_frame()
    if rows:
        df = df[df[rows] == 1].copy()
        df["game_c"] = df["game"] - df["game"].mean()
    ref = gee_reference(df, column, sm.families.Gaussian())
    got = gee(results, measure, "condition")
    name = "C(condition)[T.trust_preserved]"
    assert got["effect"] == pytest.approx(ref.params[name], rel=1e-6)
    assert got["p"] == pytest.approx(ref.pvalues[name], rel=1e-6)
    assert got["ci_low"] == pytest.approx(ref.conf_int().loc[name, 0], rel=1e-6)
    assert got["effect_name"] == "difference"


def test_commands_per_minute_per_participant_is_commands_over_minutes(fixed: dict):
    results = fixed
    desc = {(d["measure"], d["condition"]): d for d in results["descriptives"]}
    for c in ("baseline", "trust_preserved"):
        per = [
            sum(g[2] for g in GAMES[p][c]) / (sum(g[1] for g in GAMES[p][c]) / 60)
            for p in sorted(GAMES)
        ]
        assert desc[("commands_per_minute", c)]["mean"] == pytest.approx(np.mean(per), rel=1e-12)


def test_holm_within_each_family_equals_multipletests(fixed: dict):
    results = fixed
    tests = [*results["tests"], results["preference"]["test"]]
    families = {t["family"] for t in tests}
    assert {
        "confirmatory",
        "objective",
        "questionnaire",
        "replication",
        "design effects",
    } <= families
    for family in families:
        mine = [t for t in tests if t["family"] == family and t["p"] is not None]
        if not mine:
            continue
        reject, adjusted, _, _ = multipletests([t["p"] for t in mine], alpha=0.05, method="holm")
        for t, a, r in zip(mine, adjusted, reject, strict=True):
            assert t["p_adjusted"] == pytest.approx(a, rel=1e-12)
            assert t["reject"] == bool(r) and t["correction"] == "holm"
    confirmatory = {(t["measure"], t["test"]) for t in tests if t["role"] == "confirmatory"}
    assert confirmatory == {
        ("success_rate", "GEE"), ("duration", "paired t"), ("commands_per_minute", "paired t")
    }  # fmt: skip
    assert all(t["role"] == "replication" for t in tests if t["test"] == "two-sample t")
    assert results["plan"]["correction"] == "holm"
    assert "replication only" in results["design"]["supported"]["two-sample t"]


@pytest.mark.slow
def test_the_plan_stored_with_the_export_chooses_the_confirmatory_tests_and_the_method(
    tmp_path: Path,
):
    data, out = tmp_path / "data", tmp_path / "report"
    write_study(data)
    (data / "protocol.yaml").write_text(
        "name: fixed\nanalysis:\n  correction: bonferroni\n  primary:\n"
        "    - {measure: easy, test: wilcoxon}\n    - {measure: preference, test: binomial}\n"
    )
    assert main(["analyze", str(data), "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    tests = [*results["tests"], results["preference"]["test"]]
    confirmatory = [t for t in tests if t["family"] == "confirmatory"]
    assert {(t["measure"], t["test"]) for t in confirmatory} == {
        ("easy", "wilcoxon"), ("preference", "binomial")
    }  # fmt: skip
    ps = [t["p"] for t in confirmatory]
    assert [t["p_adjusted"] for t in confirmatory] == pytest.approx(
        list(multipletests(ps, method="bonferroni")[1]), rel=1e-12
    )
    html = (out / "report.html").read_text()
    assert "bonferroni" in html and "protocol.yaml" in html


def test_two_sample_d_and_its_interval(fixed: dict):
    results = fixed
    (got,) = [
        t for t in results["tests"] if t["measure"] == "commands" and t["test"] == "two-sample t"
    ]
    a = np.array([np.mean([g[2] for g in GAMES[p]["baseline"]]) for p in sorted(GAMES)])
    b = np.array([np.mean([g[2] for g in GAMES[p]["trust_preserved"]]) for p in sorted(GAMES)])
    pooled = math.sqrt((a.var(ddof=1) + b.var(ddof=1)) / 2)
    assert got["effect"] == pytest.approx((a.mean() - b.mean()) / pooled, rel=1e-12)
    t = stats.ttest_ind(a, b).statistic
    scale = math.sqrt(2 / 6)
    assert stats.nct.cdf(t, 10, got["ci_low"] / scale) == pytest.approx(0.975, abs=1e-9)
    assert stats.nct.cdf(t, 10, got["ci_high"] / scale) == pytest.approx(0.025, abs=1e-9)


def brute_rank_biserial(d: np.ndarray) -> float:
    d = d[d != 0]
    ranks = stats.rankdata(np.abs(d))
    plus, minus = ranks[d > 0].sum(), ranks[d < 0].sum()
    return (plus - minus) / (plus + minus)


def test_wilcoxon_rank_biserial_and_its_bootstrap_interval(fixed: dict):
    results = fixed
    for k, item in enumerate(("easy", "trust")):
        x = np.array([FLUENCY[p]["baseline"][k] for p in sorted(GAMES)], dtype=float)
        y = np.array([FLUENCY[p]["trust_preserved"][k] for p in sorted(GAMES)], dtype=float)
        (got,) = [t for t in results["tests"] if t["measure"] == item and t["test"] == "wilcoxon"]
        assert got["effect"] == pytest.approx(brute_rank_biserial(x - y), rel=1e-12)
        assert got["effect_name"] == "r_rb"
        ref = stats.bootstrap(
            (x - y,), lambda d: brute_rank_biserial(d) if np.any(d != 0) else 0.0,
            vectorized=False, n_resamples=analysis_stats.BOOTSTRAP_RESAMPLES,
            method="percentile", rng=np.random.default_rng(analysis_stats.BOOTSTRAP_SEED),
        )  # fmt: skip
        assert got["ci_low"] == pytest.approx(ref.confidence_interval.low, abs=1e-12)
        assert got["ci_high"] == pytest.approx(ref.confidence_interval.high, abs=1e-12)


def test_rank_biserial_with_zeros_and_ties_equals_brute_force():
    rng = np.random.default_rng(3)
    for _ in range(200):
        d = rng.integers(-3, 4, size=rng.integers(1, 12)).astype(float)
        got = float(analysis_stats.rank_biserial(d))
        assert got == (pytest.approx(brute_rank_biserial(d), rel=1e-12) if np.any(d) else 0.0)


def test_preference_clopper_pearson_equals_statsmodels(fixed: dict):
    pref = fixed["preference"]["test"]
    low, high = proportion_confint(1, 6, alpha=0.05, method="beta")
    assert pref["effect"] == pytest.approx(1 / 6)
    assert (pref["ci_low"], pref["ci_high"]) == (
        pytest.approx(low, rel=1e-12),
        pytest.approx(high, rel=1e-12),
    )


def test_chi_square_w_interval_puts_the_statistic_at_the_tails():
    prefs = {f"p{i}": c for i, c in enumerate("aaaaaaabbc")}
    _, r = analysis_stats.preference_test(prefs, ("a", "b", "c"))
    chi2 = stats.chisquare([7, 2, 1]).statistic
    assert r.effect == pytest.approx(math.sqrt(chi2 / 10), rel=1e-12)
    assert stats.ncx2.cdf(chi2, 2, r.ci_high**2 * 10) == pytest.approx(0.025, abs=1e-9)
    low_ncp = r.ci_low**2 * 10
    if low_ncp > 0:
        assert stats.ncx2.cdf(chi2, 2, low_ncp) == pytest.approx(0.975, abs=1e-9)
    else:
        assert stats.chi2.cdf(chi2, 2) <= 0.975


def test_one_order_only_leaves_period_and_order_out_with_a_line(tmp_path: Path):
    import tests.analysis.test_analyze as fixed

    saved = dict(fixed.FIRST)
    try:
        fixed.FIRST.update({p: "baseline" for p in fixed.FIRST})
        results = analyze(tmp_path)
    finally:
        fixed.FIRST.update(saved)
    terms = {t["term"] for t in results["tests"] if t["test"] == "GEE"}
    assert terms == {"condition", "game"}
    assert any("period (not separable" in n for n in results["notes"])
    assert any("order (every participant had the same order)" in n for n in results["notes"])


def test_no_variance_in_success_gives_a_line_for_the_gee(tmp_path: Path):
    same = {
        code: {"baseline": [(1, 200.0, 10), (1, 210.0, 12)], "trust_preserved": [(1, 190.0, 9)] * 2}
        for code in GAMES
    }
    results = analyze(tmp_path, games=same)
    got = gee(results, "success_rate", "condition")
    assert got["p"] is None and "no variance" in got["note"]
    assert any("GEE" in n and "no variance" in n for n in results["notes"])


def test_a_bad_analysis_plan_is_refused_with_its_reason():
    with pytest.raises(ProtocolError, match="unknown measure 'speed'"):
        parse_protocol("analysis:\n  primary:\n    - {measure: speed, test: paired_t}\n")
    with pytest.raises(ProtocolError, match="gee models a per-game outcome"):
        parse_protocol("analysis:\n  primary:\n    - {measure: easy, test: gee}\n")
    with pytest.raises(ProtocolError, match="correction"):
        parse_protocol("analysis:\n  correction: magic\n")


def test_protocol_plan_writes_the_preregistration(tmp_path: Path, capsys):
    out = tmp_path / "plan.md"
    assert main(["protocol", "plan", "li-zhang-2024", "--out", str(out)]) == 0
    text = out.read_text()
    for heading in ("1. Study information", "2. Design plan", "3. Sampling plan", "4. Variables",
                    "5. Analysis plan", "**Hypotheses.**", "**Inference criteria.**"):  # fmt: skip
        assert heading in text
    assert "H1 (success_rate, gee)" in text and "holm correction" in text
    bad = tmp_path / "bad.yaml"
    bad.write_text("analysis:\n  alpha: 2\n")
    assert main(["protocol", "plan", str(bad)]) == 2
    assert "alpha" in capsys.readouterr().err


@pytest.mark.slow
def test_every_figure_is_written_as_png_svg_and_pdf(tmp_path: Path):
    analyze(tmp_path)
    figures = tmp_path / "report" / "figures"
    for name in ("objective", "questionnaire", "trust_participants", "trust_conditions",
                 "success_position", "autonomy"):  # fmt: skip
        assert (figures / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert b"<svg" in (figures / f"{name}.svg").read_bytes()[:400], name
        assert (figures / f"{name}.pdf").read_bytes()[:5] == b"%PDF-", name
    html = (tmp_path / "report" / "report.html").read_text()
    assert 'href="figures/trust_participants.svg"' in html


@pytest.mark.slow
def test_figures_drawn_in_forked_workers_are_the_bytes_drawn_in_one_process(tmp_path: Path):
    from app.analysis.data import from_export
    from app.analysis.report import FIGURE_LIST, analyse_and_draw, write_report
    from app.analysis.study import analyse
    from tests.analysis.test_analyze import write_study

    write_study(tmp_path / "data")
    data = from_export(tmp_path / "data")
    results, serial = analyse_and_draw(data, workers=1)
    again, forked = analyse_and_draw(data, workers=2)
    assert len(serial) == len(FIGURE_LIST) and all(f is not None for f in serial)
    assert forked == serial
    assert again.to_dict() == results.to_dict() == analyse(data).to_dict()
    # the console's path: write_report drawing in its own process gives the same files
    write_report(data, results, tmp_path / "forked", forked)
    write_report(data, results, tmp_path / "here")
    for name, *_ in FIGURE_LIST:
        for kind in ("png", "svg", "pdf"):
            here = (tmp_path / "here" / "figures" / f"{name}.{kind}").read_bytes()
            assert (tmp_path / "forked" / "figures" / f"{name}.{kind}").read_bytes() == here


def test_trajectories_show_every_participant_with_bands_and_the_latent_truth():
    from app.analysis import plots
    from app.analysis.data import StudyTables

    codes = [f"p{i:02d}" for i in range(30)]  # more than the old cap of 24
    trials, windows, latent = [], [], []
    for n, code in enumerate(codes):
        trials.append({"trial": n, "participant": code, "phase": "main", "condition": "a",
                       "condition_label": "Team A", "end": 30.0, "replaced": False})  # fmt: skip
        for k in (1, 2, 3):
            post = np.zeros(11)
            post[[4, 5, 6]] = (0.25, 0.5, 0.25)
            windows.append({"trial": n, "robot": "R1", "window": k, "t_end": 10.0 * k,
                            "mean": 0.5, **{f"p{i}": post[i] for i in range(11)}})  # fmt: skip
            latent.append({"trial": n, "robot": "R1", "window": k, "t_end": 10.0 * k,
                           "trust_mean": 0.3})  # fmt: skip
    data = StudyTables(
        {"trials": trials, "windows": windows, "trust": [], "latent_trust": latent}, "fixed"
    )
    fig = plots.trust_trajectories(data, codes)
    try:
        titled = [ax.get_title() for ax in fig.axes if ax.get_title()]
        assert titled == codes
        first = fig.axes[0]

        def finite(line) -> list[float]:
            return [float(v) for v in line.get_ydata() if np.isfinite(v)]

        assert any(line.get_linestyle() == "--" and finite(line) == [0.3] * 3
                   for line in first.get_lines())  # fmt: skip
        band = first.collections[0].get_paths()[0].vertices[:, 1]
        band = band[np.isfinite(band)]
        sd = math.sqrt(0.25 * 0.01 + 0.25 * 0.01)  # brute force over the grid
        assert band.min() == pytest.approx(0.5 - sd) and band.max() == pytest.approx(0.5 + sd)
    finally:
        plots.close(fig)
    assert plots.posterior_sd(windows[0]) == pytest.approx(sd, rel=1e-12)
