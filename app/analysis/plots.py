"""The report's figures (matplotlib, off-screen; the report renders each to PNG, SVG and PDF).

- the paper's bar charts: objective measures and questionnaire items per condition, mean with
  SD error bars, and the paired test's mark (``*`` p < .05, ``**`` < .01, ``***`` < .001,
  ``n.s.``) over each pair of bars (Wilcoxon for questionnaire items);
- every participant's trust trajectory per robot over the main phase, small multiples (the
  filter's posterior mean at each window's end with a band of ± one posterior SD, the games
  of a condition one after another), with the per-game trust probe where the protocol asked
  it and, for synthetic participants, their latent trust dashed;
- trust by condition: the mean over participants per window of the condition, ± one SD, and
  the latent truth's mean in simulations;
- per-game success by position in the main phase and order of conditions;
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
from matplotlib.ticker import MaxNLocator

from app.analysis import stats
from app.analysis.data import StudyTables
from app.analysis.study import Selection, StudyResults

COLOURS = ("#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860")
ROBOT_COLOURS = {"R1": "#4c72b0", "R2": "#dd8452"}
GRID = np.round(np.arange(11) / 10, 1)  # the filter's trust grid (windows.p0 ... p10)
ROBOTS = ("R1", "R2")


def _subplots(*args: Any, **kwargs: Any) -> Any:
    """`plt.subplots` with each title at y = 1 (the default's place) instead of matplotlib's
    automatic placement, which lays out every axis's tick labels once more in each format to
    find the top of the axes: no figure here has ticks or an offset above its axes, so the
    files are the same bytes, drawn faster."""
    with matplotlib.rc_context({"axes.titley": 1.0}):
        return plt.subplots(*args, **kwargs)


def prepare() -> None:
    """Load what drawing in every format needs (the SVG and PDF backends, fontTools, PIL's
    plugins), so that
    processes forked afterwards to draw inherit it instead of each loading it again."""
    import matplotlib.backends.backend_pdf
    import matplotlib.backends.backend_svg  # noqa: F401
    from PIL import Image

    Image.preinit()  # the image plugins a PNG's writing loads


def _png(fig: Any) -> Any:
    """The figure itself: the report renders it to PNG (embedded) and to SVG and PDF files."""
    return fig


#: the formats every figure is written in, beside the PNG embedded in report.html
FORMATS = ("png", "svg", "pdf")


def render(fig: Any, fmt: str) -> bytes:
    """`fig` as `fmt` bytes (fixed metadata, so the same data give the same files)."""
    buf = io.BytesIO()
    metadata: dict[str, Any] = {"png": {"Software": None}, "svg": {"Date": None},
                                "pdf": {"CreationDate": None, "Producer": None}}[fmt]  # fmt: skip
    # a fixed salt for the SVG's element ids (by default a new random one each time)
    with matplotlib.rc_context({"svg.hashsalt": "sartrust"}):
        fig.savefig(buf, format=fmt, dpi=100, metadata=metadata)
    return buf.getvalue()


def close(fig: Any) -> None:
    plt.close(fig)


def _label(results: Selection | StudyResults, c: str) -> str:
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


def objective_bars(results: StudyResults) -> Any:
    fig, axes = _subplots(1, len(stats.OBJECTIVE), figsize=(3.3 * len(stats.OBJECTIVE), 3.6))
    for ax, measure in zip(axes, stats.OBJECTIVE, strict=True):
        _bars(ax, results, measure, "paired t", stats.MEASURE_TITLES[measure])
    fig.suptitle(
        "Objective measures: mean ± SD over participants (paired t-test, p adjusted within "
        "its family)",
        fontsize=10,
    )
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.16, top=0.82, wspace=0.3)
    return _png(fig)


def subjective_bars(results: StudyResults) -> Any:
    items = list(results.measures.likert)
    if not items:
        return None
    cols = min(5, len(items))
    rows = math.ceil(len(items) / cols)
    fig, axes = _subplots(rows, cols, figsize=(2.4 * cols, 3.0 * rows), squeeze=False)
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


def posterior_sd(w: dict[str, Any]) -> float | None:
    """The SD of a window's posterior over the grid 0, 0.1, ..., 1 (None: no posterior)."""
    probs = [w.get(f"p{i}") for i in range(len(GRID))]
    if any(p is None for p in probs) or w.get("mean") is None:
        return None
    p = np.array(probs, dtype=float)
    return float(math.sqrt(max(0.0, float(np.sum(p * (GRID - float(w["mean"])) ** 2)))))


def _latent(data: StudyTables) -> dict[tuple[int, str], list[tuple[float, float]]]:
    """(trial, robot) -> [(t_end, latent trust mean)] of synthetic participants."""
    out: dict[tuple[int, str], list[tuple[float, float]]] = {}
    for r in data.tables.get("latent_trust", []):
        if r.get("trust_mean") is not None:
            out.setdefault((r["trial"], r["robot"]), []).append((r["t_end"], r["trust_mean"]))
    return {k: sorted(v) for k, v in out.items()}


def trust_trajectories(data: StudyTables, participants: Sequence[str]) -> Any:
    """Small multiples: every participant's trust per robot over the main phase, the posterior
    mean with a band of ± one posterior SD, the probe answers, and (simulations) the latent
    truth dashed."""
    games = _main_games(data)
    windows: dict[int, list[dict[str, Any]]] = {}
    for w in data["windows"]:
        windows.setdefault(w["trial"], []).append(w)
    probes: dict[int, dict[str, float]] = {}
    for r in data["trust"]:
        if r["phase"] == "main" and r["source"] == "probe":
            probes.setdefault(r["trial"], {})[r["receiver"]] = r["trust"]
    latent = _latent(data)
    shown = [p for p in participants if games.get(p)]
    if not shown:
        return None
    cols = min(4, len(shown))
    rows = math.ceil(len(shown) / cols)
    fig, axes = _subplots(
        rows, cols, figsize=(3.4 * cols, 2.2 * rows + 0.9), squeeze=False, sharey=True
    )
    gap = [np.nan]
    for ax, code in zip(axes.flat, shown, strict=False):
        offset = 0.0
        last_condition = None
        # one line, band and latent line per robot for the whole phase (NaN between games):
        # a few artists per panel, not a few per game, so that drawing stays fast
        xs: dict[str, list[float]] = {r: [] for r in ROBOTS}
        ys: dict[str, list[float]] = {r: [] for r in ROBOTS}
        sds: dict[str, list[float]] = {r: [] for r in ROBOTS}
        lx: dict[str, list[float]] = {r: [] for r in ROBOTS}
        ly: dict[str, list[float]] = {r: [] for r in ROBOTS}
        px: dict[str, list[float]] = {r: [] for r in ROBOTS}
        py: dict[str, list[float]] = {r: [] for r in ROBOTS}
        for g in games[code]:
            if g["condition"] != last_condition:
                ax.axvline(offset, color="grey", linewidth=0.8)
                ax.text(offset, 1.02, f" {g.get('condition_label') or g['condition']}",
                        fontsize=6, va="bottom")  # fmt: skip
                last_condition = g["condition"]
            ws = sorted(windows.get(g["trial"], []), key=lambda w: (w["robot"], w["window"]))
            for robot in ROBOTS:
                mine = [w for w in ws if w["robot"] == robot and w["mean"] is not None]
                xs[robot] += [offset + w["t_end"] for w in mine] + gap
                ys[robot] += [float(w["mean"]) for w in mine] + gap
                sds[robot] += [posterior_sd(w) or 0.0 for w in mine] + gap
                for t, v in latent.get((g["trial"], robot), []):
                    lx[robot].append(offset + t)
                    ly[robot].append(v)
                lx[robot] += gap
                ly[robot] += gap
                probe = probes.get(g["trial"], {}).get(robot)
                if probe is not None:
                    px[robot].append(offset + g["end"])
                    py[robot].append(probe)
            offset += float(g["end"] or 0.0)
        for robot in ROBOTS:
            colour = ROBOT_COLOURS[robot]
            if any(math.isfinite(v) for v in ys[robot]):
                x, y, sd = (np.array(v, dtype=float) for v in (xs[robot], ys[robot], sds[robot]))
                ax.fill_between(x, np.clip(y - sd, 0, 1), np.clip(y + sd, 0, 1), color=colour,
                                alpha=0.2, linewidth=0)  # fmt: skip
                ax.plot(x, y, color=colour, linewidth=1.1)
            if any(math.isfinite(v) for v in ly[robot]):
                ax.plot(lx[robot], ly[robot], color=colour, linestyle="--", linewidth=0.9)
            if px[robot]:
                ax.plot(px[robot], py[robot], "o", color=colour, markersize=3.5,
                        markeredgecolor="black", linestyle="")  # fmt: skip
        ax.set_ylim(0, 1.1)
        # few ticks: drawing ticks and their labels is most of a panel's cost, in every format
        ax.set_yticks((0.0, 0.5, 1.0))
        ax.xaxis.set_major_locator(MaxNLocator(nbins=3, integer=True))
        ax.set_title(code, fontsize=7)
        ax.tick_params(labelsize=6)
    for ax in list(axes.flat)[len(shown) :]:
        ax.axis("off")
    handles = [
        plt.Line2D([], [], color=c, label=f"{r} estimate ± SD") for r, c in ROBOT_COLOURS.items()
    ]
    if latent:
        handles += [
            plt.Line2D([], [], color="grey", linestyle="--", label="latent trust (simulated)")
        ]
    handles.append(plt.Line2D([], [], marker="o", linestyle="", color="grey",
                              markeredgecolor="black", label="probe"))  # fmt: skip
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=7)
    fig.suptitle(
        "Trust over the main phase, every participant\n(posterior mean ± one posterior SD per "
        "window; game time, games in play order)",
        fontsize=8,
    )
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.6 / (2.2 * rows + 0.9) + 0.03,
                        top=1 - 0.75 / (2.2 * rows + 0.9), hspace=0.55, wspace=0.08)  # fmt: skip
    return fig


def _mean_sd_band(ax: Any, by_k: dict[int, list[float]], colour: str, label: str) -> None:
    """The mean over participants at each window of the condition, with a band of ± one SD."""
    ks = sorted(by_k)
    mean = np.array([np.mean(by_k[k]) for k in ks])
    sd = np.array([np.std(by_k[k]) for k in ks])
    ax.plot(ks, mean, color=colour, label=label)
    ax.fill_between(ks, mean - sd, mean + sd, color=colour, alpha=0.2, linewidth=0)


def _finish_window_axis(ax: Any, title: str) -> None:
    """Title, window axis and [0, 1] scale; the legend, or "no windows" when nothing was drawn."""
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("window of the condition", fontsize=8)
    ax.set_ylim(0, 1)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "no windows", ha="center", transform=ax.transAxes, fontsize=8)


def trust_by_condition(data: StudyTables, results: Selection) -> Any:
    """Per condition and robot: the mean over participants of the posterior mean per window of
    the condition, a band of ± one SD over participants, and (simulations) the latent truth's
    mean dashed."""
    condition_of = {t["trial"]: t["condition"] for t in data["trials"] if t["phase"] == "main"}
    owner = {t["trial"]: t["participant"] for t in data["trials"]}
    chosen = set(results.analysed)
    estimate: dict[tuple[str, str], dict[int, list[float]]] = {}
    k_of: dict[tuple[int, str, int], int] = {}
    for w in data["windows"]:
        c = condition_of.get(w["trial"])
        if c is None or owner.get(w["trial"]) not in chosen or w["mean"] is None:
            continue
        k = int(w["condition_window"] or w["window"])
        k_of[(w["trial"], w["robot"], int(w["window"]))] = k
        estimate.setdefault((c, w["robot"]), {}).setdefault(k, []).append(float(w["mean"]))
    if not estimate:
        return None
    truth: dict[tuple[str, str], dict[int, list[float]]] = {}
    for r in data.tables.get("latent_trust", []):
        c = condition_of.get(r["trial"])
        at = k_of.get((r["trial"], r["robot"], int(r["window"])))
        if c is None or at is None or r.get("trust_mean") is None:
            continue
        truth.setdefault((c, r["robot"]), {}).setdefault(at, []).append(float(r["trust_mean"]))
    fig, axes = _subplots(1, 2, figsize=(10, 3.4), sharey=True)
    for ax, robot in zip(axes, ROBOTS, strict=True):
        for i, c in enumerate(results.conditions):
            colour = COLOURS[i % len(COLOURS)]
            by_k = estimate.get((c, robot))
            if not by_k:
                continue
            _mean_sd_band(ax, by_k, colour, _label(results, c).replace("\n", " "))
            latent = truth.get((c, robot))
            if latent:
                lk = sorted(latent)
                ax.plot(lk, [np.mean(latent[k]) for k in lk], color=colour, linestyle="--",
                        label=f"{_label(results, c).splitlines()[0]}: latent (simulated)")  # fmt: skip
        _finish_window_axis(ax, f"{robot}: trust estimate per window of the condition")
    fig.suptitle("Trust by condition (mean ± SD over participants)", fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.15, top=0.82, wspace=0.1)
    return fig


def success_by_position(data: StudyTables, results: Selection) -> Any:
    """Per order of conditions: the share of successful games at each position of the main
    phase (block × games + game), each point in its condition's colour, with the number of
    games; the practice effect and the order effect as the GEE sees them."""
    chosen = set(results.analysed)
    games = [
        t for t in data["trials"]
        if t["participant"] in chosen and t["phase"] == "main" and t["status"] == "ended"
        and t.get("success") is not None and t["condition"] in results.conditions
    ]  # fmt: skip
    if not games:
        return None
    per_block = max(int(t.get("index") or 0) for t in games) or 1
    mine: dict[str, dict[str, float]] = {}
    for t in games:
        place = float(t["block"]) if t.get("block") is not None else 0.0
        mine.setdefault(t["participant"], {}).setdefault(t["condition"], place)
    order_of = {p: " → ".join(sorted(c, key=lambda k: c[k])) for p, c in mine.items()}
    cells: dict[tuple[str, int], list[tuple[str, float]]] = {}
    for t in games:
        pos = int(t.get("block") or 0) * per_block + int(t.get("index") or 1)
        cells.setdefault((order_of[t["participant"]], pos), []).append(
            (t["condition"], 1.0 if t["success"] else 0.0)
        )
    orders = sorted({o for o, _ in cells})
    fig, ax = _subplots(figsize=(8, 3.6))
    colour_of = {c: COLOURS[i % len(COLOURS)] for i, c in enumerate(results.conditions)}
    styles = ("-", "--", ":", "-.")
    for j, order in enumerate(orders):
        pts = sorted((pos, v) for (o, pos), v in cells.items() if o == order)
        xs = [pos for pos, _ in pts]
        ys = [float(np.mean([x for _, x in v])) for _, v in pts]
        ax.plot(xs, ys, color="grey", linestyle=styles[j % len(styles)], linewidth=1,
                label=f"order {order}")  # fmt: skip
        for (pos, v), y in zip(pts, ys, strict=True):
            ax.plot([pos], [y], "o", color=colour_of[v[0][0]], markersize=5)
    for c, colour in colour_of.items():
        ax.plot([], [], "o", color=colour, label=_label(results, c).replace("\n", " "))
    ax.set_xlabel("game in the main phase (position)", fontsize=8)
    ax.set_ylabel("share of successful games", fontsize=8)
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("Success per game by position and order of conditions", fontsize=10)
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.14, top=0.88)
    return fig


def autonomy_over_time(data: StudyTables, results: Selection) -> Any:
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
    fig, axes = _subplots(1, 2, figsize=(10, 3.4), sharey=True)
    for ax, robot in zip(axes, ("R1", "R2"), strict=True):
        for i, c in enumerate(results.conditions):
            by_k = series.get((c, robot))
            if not by_k:
                continue
            colour = COLOURS[i % len(COLOURS)]
            _mean_sd_band(ax, by_k, colour, _label(results, c).replace("\n", " "))
        _finish_window_axis(ax, f"{robot}: autonomy decided after each window")
    fig.suptitle("Autonomy over time per condition (mean ± SD over participants)", fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.15, top=0.82, wspace=0.1)
    return _png(fig)


__all__ = [
    "FORMATS",
    "autonomy_over_time",
    "close",
    "objective_bars",
    "posterior_sd",
    "prepare",
    "render",
    "subjective_bars",
    "success_by_position",
    "trust_by_condition",
    "trust_trajectories",
]
