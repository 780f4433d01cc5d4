"""``report.html`` (one self-contained file, plots embedded as PNG), ``results.json`` and
``results.csv`` (one row per descriptive and per test), and every figure as PNG, SVG and PDF in
``figures/``."""

from __future__ import annotations

import base64
import contextlib
import csv
import gc
import json
import math
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from jinja2 import Environment, select_autoescape

from app.analysis import plots
from app.analysis.data import StudyTables
from app.analysis.study import Selection, StudyResults, analyse, select
from app.study.protocol.analysis import AnalysisPlan

RESULT_COLUMNS = (
    "kind",
    "measure",
    "test",
    "condition",
    "condition_a",
    "condition_b",
    "n",
    "mean",
    "sd",
    "mean_a",
    "mean_b",
    "statistic",
    "df",
    "p",
    "effect",
    "ci_low",
    "ci_high",
    "note",
    "participants_left_out",
    "effect_name",
    "term",
    "family",
    "role",
    "p_adjusted",
    "correction",
    "reject",
)

TEMPLATE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>SARTrust analysis</title>
<style>
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:.9em}
td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f3f3f3}td.l,th.l{text-align:left}
.note{background:#fff6dd;border-left:4px solid #e0b000;padding:.4em .8em;margin:.3em 0}
img{max-width:100%;display:block;margin:.5em 0 1.5em}
</style></head><body>
<h1>SARTrust analysis</h1>
<p>Data: <code>{{ r.source }}</code>. Conditions:
{% for c in r.conditions %}<b>{{ c }}</b>{% if r.labels.get(c) %} ({{ r.labels[c] }}){% endif %}{% if not loop.last %}, {% endif %}{% endfor %}.
{{ r.analysed|length }} participant(s) analysed (completed, not excluded, not withdrawn).</p>
{% if r.running_note %}<div class="note" role="alert"><b>Partial analysis:</b> {{ r.running_note }}.</div>{% endif %}
{% if r.notes %}<h2>Notes</h2>{% for n in r.notes %}<div class="note">{{ n }}</div>{% endfor %}{% endif %}
<h2>Participants left out</h2>
{% if r.left_out %}<table><tr><th class="l">participant</th><th class="l">status</th><th class="l">why</th></tr>
{% for x in r.left_out %}<tr><td class="l"><code>{{ x.participant }}</code></td><td class="l">{{ x.status }}</td><td class="l">{{ x.reason }}</td></tr>{% endfor %}</table>
{% else %}<p>None.</p>{% endif %}
<h2>Per condition</h2>
<table><tr><th class="l">measure</th>{% for c in r.conditions %}<th>{{ c }}: mean (SD), n</th>{% endfor %}</tr>
{% for m in measures %}<tr><td class="l">{{ m }}</td>{% for c in r.conditions %}{% set d = desc[(m, c)] %}<td>{{ fmt(d.mean) }} ({{ fmt(d.sd) }}), {{ d.n }}</td>{% endfor %}</tr>{% endfor %}
</table>
<h2>Design</h2>
<p>{{ r.design.kind }} design, {{ r.conditions|length }} condition(s); orders of conditions:
{% for o, k in r.design.orders.items() %}{{ o }} ({{ k }}){% if not loop.last %}, {% endif %}{% else %}none{% endfor %}.</p>
<table><tr><th class="l">test</th><th class="l">what this design supports</th></tr>
{% for t, why in r.design.supported.items() %}<tr><td class="l">{{ t }}</td><td class="l">{{ why }}</td></tr>{% endfor %}</table>
<h2>Analysis plan</h2>
<p>From {{ r.plan_source }}. Confirmatory (declared before data collection):</p>
<ul>{% for p in r.plan.primary %}<li><b>{{ p.measure }}</b>, {{ p.test }}{% if p.hypothesis %}: {{ p.hypothesis }}{% endif %}</li>{% endfor %}</ul>
<p>p-values are adjusted within each family by <b>{{ r.plan.correction }}</b> (statsmodels'
multipletests) at &alpha; = {{ r.plan.alpha }}; "adj. p" is the adjusted value, "reject" the
decision. Everything outside the confirmatory family is exploratory; the two-sample t-tests
are the paper's replication only.</p>
<h2>Tests</h2>
{% for family in families %}{% set rows = by_family.get(family, []) %}{% if rows %}
<h3>{{ family|capitalize }}{% if family == "confirmatory" %} (the plan's primary tests){% elif family == "replication" %} (the paper's two-sample t: replication only, not supported by a within-subject design){% else %} (exploratory){% endif %}</h3>
<table><tr><th class="l">measure</th><th class="l">test</th><th class="l">conditions / term</th><th>N</th><th>statistic</th><th>df</th><th>p</th><th>adj. p</th><th>reject</th><th class="l">effect [95% CI]</th><th class="l">note</th></tr>
{% for t in rows %}<tr><td class="l">{{ t.measure }}</td><td class="l">{{ t.test }}{% if t.term and t.term != "condition" %}: {{ t.term }}{% endif %}</td><td class="l">{% if t.condition_a %}{{ t.condition_b }} vs {{ t.condition_a }}{% else %}{{ t.condition_b }}{% endif %}</td><td>{{ t.n }}</td><td>{{ fmt(t.statistic) }}</td><td>{{ fmt(t.df, 0) }}</td><td>{{ fmt(t.p, 4) }}</td><td>{{ fmt(t.p_adjusted, 4) }} {{ stars(t.p_adjusted) }}</td><td>{% if t.reject is not none %}{{ "yes" if t.reject else "no" }}{% endif %}</td><td class="l">{% if t.effect is not none %}{{ t.effect_name }} {{ fmt(t.effect) }}{% if t.ci_low is not none %} [{{ fmt(t.ci_low) }}, {{ fmt(t.ci_high) }}]{% endif %}{% endif %}</td><td class="l">{{ t.note }}</td></tr>{% endfor %}
</table>{% endif %}{% endfor %}
<h2>Preference</h2>
<p>{% for c, k in r.preference_counts.items() %}{{ c }}: {{ k }}{% if not loop.last %}, {% endif %}{% endfor %}.
{% if r.preference.p is not none %}{{ r.preference.test }} test: p = {{ fmt(r.preference.p, 4) }}; {{ r.preference.effect_name }} {{ fmt(r.preference.effect) }} [{{ fmt(r.preference.ci_low) }}, {{ fmt(r.preference.ci_high) }}]{% else %}{{ r.preference.note }}{% endif %}</p>
<h2>Plots</h2>
<p>Each figure is also in <code>figures/</code> as PNG, SVG and PDF.</p>
{% for title, png, name in images %}<h3>{{ title }}</h3><img alt="{{ title }}" src="data:image/png;base64,{{ png }}"><p><a href="figures/{{ name }}.svg">SVG</a> · <a href="figures/{{ name }}.pdf">PDF</a> · <a href="figures/{{ name }}.png">PNG</a></p>{% endfor %}
</body></html>
"""


def fmt(x: float | None, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{digits}f}"


def write_results(results: StudyResults, out: Path) -> None:
    (out / "results.json").write_text(
        json.dumps(results.to_dict(), indent=1, sort_keys=True) + "\n", encoding="utf-8"
    )
    with open(out / "results.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, RESULT_COLUMNS, lineterminator="\n")
        w.writeheader()
        for d in results.descriptives:
            w.writerow(
                {
                    "kind": "descriptive",
                    "measure": d.measure,
                    "condition": d.condition,
                    "n": d.n,
                    "mean": _num(d.mean),
                    "sd": _num(d.sd),
                    "participants_left_out": "|".join(d.missing),
                }
            )
        for t in [*results.tests, results.preference]:
            row = {
                k: _num(v)
                if isinstance(v, float)
                else ("true" if v else "false")
                if isinstance(v, bool)
                else v
                for k, v in t.to_dict().items()
            }
            row["participants_left_out"] = "|".join(t.dropped)
            row.pop("dropped", None)
            w.writerow({"kind": "test", **row})


def _num(x: float | None) -> str:
    return "" if x is None else repr(float(x))


#: the report's figures in report.html's order: (file name, title, maker, what it needs). Each
#: is written as PNG, SVG and PDF into FIGURES/ and embedded in report.html as PNG. A maker that
#: needs the `selection` (who is analysed, in which conditions) is given a Selection and can be
#: drawn while the tests run; one that needs the `results` is given the StudyResults.
FIGURE_LIST: tuple[tuple[str, str, Callable[[StudyTables, Any], Any], str], ...] = (
    ("objective", "Objective measures", lambda d, r: plots.objective_bars(r), "results"),
    ("questionnaire", "Questionnaire items", lambda d, r: plots.subjective_bars(r), "results"),
    ("trust_participants", "Trust trajectories of every participant",
     lambda d, s: plots.trust_trajectories(d, s.analysed), "selection"),
    ("trust_conditions", "Trust by condition", plots.trust_by_condition, "selection"),
    ("success_position", "Success per game by position and order", plots.success_by_position,
     "selection"),
    ("autonomy", "Autonomy over time", plots.autonomy_over_time, "selection"),
)  # fmt: skip
FIGURES = "figures"

Drawn = dict[str, bytes] | None  # a figure as {format: bytes}, None where it has nothing to show

# what forked drawing workers inherit: set just before the pool forks them, cleared after
_inherited: tuple[StudyTables, Selection] | None = None


def _draw(index: int, data: StudyTables, given: Selection | StudyResults) -> Drawn:
    fig = FIGURE_LIST[index][2](data, given)
    if fig is None:
        return None
    try:
        return {kind: plots.render(fig, kind) for kind in plots.FORMATS}
    finally:
        plots.close(fig)


def _draw_inherited(index: int) -> Drawn:
    assert _inherited is not None
    return _draw(index, *_inherited)


@contextlib.contextmanager
def _frozen_heap() -> Iterator[None]:
    """Drawing allocates many short-lived objects, and each of the garbage collector's full
    collections walks the whole heap, most of it the loaded libraries (a tenth of a second
    each with matplotlib, scipy and pandas): while drawing, what is on the heap is frozen
    (``gc.freeze``, again after more is loaded), so that full collections leave it out, and
    drawing workers forked meanwhile do not write to its pages. A heap frozen already by the
    caller stays frozen."""
    outer = gc.get_freeze_count() > 0
    gc.freeze()
    try:
        yield
    finally:
        if not outer:
            gc.unfreeze()


def _forkable(workers: int) -> bool:
    return workers >= 2 and "fork" in multiprocessing.get_all_start_methods()


def analyse_and_draw(
    data: StudyTables, plan: AnalysisPlan | None = None, workers: int | None = None
) -> tuple[StudyResults, list[Drawn]]:
    """The analysis and every figure of FIGURE_LIST (in its order).

    Drawing is most of a report's time. The figures that need only the selection (the
    trajectories are the biggest) are drawn in up to `workers` forked processes (default: one
    per CPU, at most 2) while this process runs the tests and then draws the figures that need
    their results; the files are the same bytes as when all are drawn here (`workers=1`, or
    where fork is not available)."""
    global _inherited
    workers = min(2, os.cpu_count() or 1) if workers is None else workers
    selection = select(data)
    early = [i for i, f in enumerate(FIGURE_LIST) if f[3] == "selection"]
    late = [i for i, f in enumerate(FIGURE_LIST) if f[3] == "results"]
    drawn: dict[int, Drawn] = {}
    if not _forkable(workers):
        with _frozen_heap():
            drawn = {i: _draw(i, data, selection) for i in early}
            results = analyse(data, plan, selection=selection)
            gc.freeze()  # statsmodels and pandas, loaded by the tests
            drawn |= {i: _draw(i, data, results) for i in late}
        return results, [drawn[i] for i in range(len(FIGURE_LIST))]
    _inherited = (data, selection)
    plots.prepare()
    try:
        context = multiprocessing.get_context("fork")
        with _frozen_heap(), ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
            # every task is submitted before anything else runs here, so that every worker is
            # forked while _inherited holds this report's data
            pending = {i: pool.submit(_draw_inherited, i) for i in early}
            results = analyse(data, plan, selection=selection)
            gc.freeze()  # statsmodels and pandas, loaded by the tests
            drawn = {i: _draw(i, data, results) for i in late}
            drawn |= {i: future.result() for i, future in pending.items()}
    finally:
        _inherited = None
    return results, [drawn[i] for i in range(len(FIGURE_LIST))]


def write_report(
    data: StudyTables,
    results: StudyResults,
    out: Path,
    drawn: Sequence[Drawn] | None = None,
) -> Path:
    """report.html, results.json/.csv and FIGURES/ for `results`; `drawn`: the figures of
    FIGURE_LIST already drawn (analyse_and_draw), else they are drawn here."""
    out.mkdir(parents=True, exist_ok=True)
    write_results(results, out)
    figures = out / FIGURES
    figures.mkdir(exist_ok=True)
    if drawn is None:
        with _frozen_heap():
            drawn = [_draw(i, data, results) for i in range(len(FIGURE_LIST))]
    images = []
    for (name, title, _, _), files in zip(FIGURE_LIST, drawn, strict=True):
        if files is None:
            continue
        for kind, content in files.items():
            (figures / f"{name}.{kind}").write_bytes(content)
        images.append((title, base64.b64encode(files["png"]).decode("ascii"), name))
    desc = {(d.measure, d.condition): d for d in results.descriptives}
    env = Environment(autoescape=select_autoescape(default=True, default_for_string=True))
    from app.analysis.multiplicity import FAMILIES
    from app.analysis.stats import stars

    by_family: dict[str, list[object]] = {}
    for t in results.all_tests:
        by_family.setdefault(t.family, []).append(t)
    html = env.from_string(TEMPLATE).render(
        r=results,
        families=FAMILIES,
        by_family=by_family,
        measures=list(results.measures.values),
        desc=desc,
        images=images,
        fmt=fmt,
        stars=stars,
    )
    path = out / "report.html"
    path.write_text(html, encoding="utf-8")
    return path


__all__ = ["FIGURE_LIST", "RESULT_COLUMNS", "analyse_and_draw", "write_report", "write_results"]
