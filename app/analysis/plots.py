"""The report's figures (matplotlib, rendered off-screen to PNG bytes).

- the paper's bar charts: objective measures and questionnaire items per condition, mean with
  SD error bars, and the paired test's mark (``*`` p < .05, ``**`` < .01, ``***`` < .001,
  ``n.s.``) over each pair of bars (Wilcoxon for questionnaire items);
- each participant's trust trajectory per robot over the main phase (the filter's posterior
  mean at each window's end, the games of a condition one after another), with the per-game
  trust probe where the protocol asked it;
- autonomy over time per condition (mean over participants, per window of the condition, with
  a band of one SD).
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from app.analysis import stats
from app.analysis.data import StudyTables
from app.analysis.study import StudyResults

COLOURS = ("#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860")
ROBOT_COLOURS = {"R1": "#4c72b0", "R2": "#dd8452"}
MAX_TRAJECTORIES = 24


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def _label(results: StudyResults, c: str) -> str:
    label = results.labels.get(c)
    return f"{c}\n({label})" if label else c


def _test(results: StudyResults, measure: str, kind: str) -> stats.TestResult | None:
    for t in results.tests:
        if t.measure == measure and t.test == kind:
            return t
    return None


def _bars(ax: Any, results: StudyResults, measure: str, kind: str, title: str) -> None:
    desc = {d.condition: d for d in results.descriptives if d.measure == measure}
    xs = np.arange(len(results.conditions))
    means = [desc[c].mean if desc[c].mean is not None else 0.0 for c in results.conditions]
    sds = [desc[c].sd or 0.0 for c in results.conditions]
    ax.bar(xs, means, yerr=sds, capsize=4, color=COLOURS[: len(xs)], alpha=0.85)
    ax.set_xticks(xs, [_label(results, c) for c in results.conditions], fontsize=8)
    ax.set_title(title, fontsize=10)
    for x, c in zip(xs, results.conditions, strict=True):
        if desc[c].n == 0:
            ax.text(x, 0, "no data", ha="center", va="bottom", fontsize=8)
    test = _test(results, measure, kind)
    if test is not None and len(xs) == 2:
        top = max((m + s for m, s in zip(means, sds, strict=True) if m is not None), default=0.0)
        top = top if top > 0 else 1.0
        y = top * 1.08
        ax.plot([0, 0, 1, 1], [y * 0.97, y, y, y * 0.97], color="black", linewidth=1)
        p = test.p_adjusted if test.p_adjusted is not None else test.p
        mark = stats.stars(p) if p is not None else "not tested"
        ax.text(0.5, y * 1.01, mark, ha="center", va="bottom", fontsize=9)
        ax.set_ylim(0, y * 1.15)


def objective_bars(results: StudyResults) -> bytes:
    fig, axes = plt.subplots(1, len(stats.OBJECTIVE), figsize=(3.3 * len(stats.OBJECTIVE), 3.6))
    for ax, measure in zip(axes, stats.OBJECTIVE, strict=True):
        _bars(ax, results, measure, "paired t", stats.MEASURE_TITLES[measure])
    fig.suptitle(
        "Objective measures: mean ± SD over participants (paired t-test, p adjusted within "
        "its family)",
        fontsize=10,
    )
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.16, top=0.82, wspace=0.3)
    return _png(fig)


def subjective_bars(results: StudyResults) -> bytes | None:
    items = list(results.measures.likert)
    if not items:
        return None
    cols = min(5, len(items))
    rows = math.ceil(len(items) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.4 * cols, 3.0 * rows), squeeze=False)
    for ax, item in zip(axes.flat, items, strict=False):
        _bars(ax, results, item, "wilcoxon", item)
    for ax in list(axes.flat)[len(items) :]:
        ax.axis("off")
    fig.suptitle("Questionnaire items: mean ± SD (Wilcoxon signed-rank test)", fontsize=10)
    fig.subplots_adjust(
        left=0.06, right=0.98, bottom=0.1, top=1 - 0.8 / (3.0 * rows), hspace=0.6, wspace=0.4
    )
    return _png(fig)


def _main_games(data: StudyTables) -> dict[str, list[dict[str, Any]]]:
    games: dict[str, list[dict[str, Any]]] = {}
    for t in data["trials"]:
        if t["phase"] == "main" and not t.get("replaced"):
            games.setdefault(t["participant"], []).append(t)
    return games


def trust_trajectories(data: StudyTables, participants: Sequence[str]) -> bytes | None:
    games = _main_games(data)
    windows: dict[int, list[dict[str, Any]]] = {}
    for w in data["windows"]:
        windows.setdefault(w["trial"], []).append(w)
    probes: dict[int, dict[str, float]] = {}
    for r in data["trust"]:
        if r["phase"] == "main" and r["source"] == "probe":
            probes.setdefault(r["trial"], {})[r["receiver"]] = r["trust"]
    shown = [p for p in participants if games.get(p)][:MAX_TRAJECTORIES]
    if not shown:
        return None
    cols = min(3, len(shown))
    rows = math.ceil(len(shown) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.8 * rows + 0.6), squeeze=False)
    for ax, code in zip(axes.flat, shown, strict=False):
        offset = 0.0
        last_condition = None
        for g in games[code]:
            if g["condition"] != last_condition:
                ax.axvline(offset, color="grey", linewidth=0.8)
                ax.text(
                    offset,
                    1.02,
                    f" {g.get('condition_label') or g['condition']}",
                    fontsize=7,
                    va="bottom",
                )
                last_condition = g["condition"]
            ws = sorted(windows.get(g["trial"], []), key=lambda w: (w["robot"], w["window"]))
            for robot in ("R1", "R2"):
                pts = [
                    (offset + w["t_end"], w["mean"])
                    for w in ws
                    if w["robot"] == robot and w["mean"] is not None
                ]
                if pts:
                    x, y = zip(*pts, strict=True)
                    ax.plot(x, y, color=ROBOT_COLOURS[robot], linewidth=1.2)
                probe = probes.get(g["trial"], {}).get(robot)
                if probe is not None:
                    ax.plot(
                        [offset + g["end"]],
                        [probe],
                        "o",
                        color=ROBOT_COLOURS[robot],
                        markersize=4,
                        markeredgecolor="black",
                    )
            offset += float(g["end"] or 0.0)
        ax.set_ylim(0, 1.1)
        ax.set_title(code, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(shown) :]:
        ax.axis("off")
    handles = [plt.Line2D([], [], color=c, label=f"{r} estimate") for r, c in ROBOT_COLOURS.items()]
    handles.append(
        plt.Line2D(
            [], [], marker="o", linestyle="", color="grey", markeredgecolor="black", label="probe"
        )
    )
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8)
    fig.suptitle(
        "Trust over the main phase (posterior mean per window; game time, games in play order)",
        fontsize=10,
    )
    return _png(fig)


def autonomy_over_time(data: StudyTables, results: StudyResults) -> bytes | None:
    condition_of = {t["trial"]: t["condition"] for t in data["trials"] if t["phase"] == "main"}
    owner = {t["trial"]: t["participant"] for t in data["trials"]}
    chosen = set(results.analysed)
    series: dict[tuple[str, str], dict[int, list[float]]] = {}
    for w in data["windows"]:
        c = condition_of.get(w["trial"])
        if c is None or owner.get(w["trial"]) not in chosen or w["autonomy"] is None:
            continue
        k = w["condition_window"] or w["window"]
        series.setdefault((c, w["robot"]), {}).setdefault(int(k), []).append(float(w["autonomy"]))
    if not series:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4), sharey=True)
    for ax, robot in zip(axes, ("R1", "R2"), strict=True):
        for i, c in enumerate(results.conditions):
            by_k = series.get((c, robot))
            if not by_k:
                continue
            ks = sorted(by_k)
            mean = np.array([np.mean(by_k[k]) for k in ks])
            sd = np.array([np.std(by_k[k]) for k in ks])
            ax.plot(
                ks,
                mean,
                color=COLOURS[i % len(COLOURS)],
                label=_label(results, c).replace("\n", " "),
            )
            ax.fill_between(ks, mean - sd, mean + sd, color=COLOURS[i % len(COLOURS)], alpha=0.2)
        ax.set_title(f"{robot}: autonomy decided after each window", fontsize=9)
        ax.set_xlabel("window of the condition", fontsize=8)
        ax.set_ylim(0, 1)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "no windows", ha="center", transform=ax.transAxes, fontsize=8)
    fig.suptitle("Autonomy over time per condition (mean ± SD over participants)", fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.15, top=0.82, wspace=0.1)
    return _png(fig)


__all__ = ["autonomy_over_time", "objective_bars", "subjective_bars", "trust_trajectories"]
