"""Why the synthetic participant's latent trust is lower at a game's end than during it.

One cell's data as ``sartrust validate`` draws it (same seeds), with the participant's
``LatentTrust`` instrumented (its methods wrapped to log what each step changed; the data
drawn are the same to the last bit). Every change of a robot's latent trust in a main trial is
put to one mechanism: the relaxation toward the set point, the "pointless" drain (a robot seen
heading for or standing at a building that needs nobody), or an event of each kind (success,
comply, refusal, the trial-loss ``failure`` and ``obeyed_wrong`` at the end, the validity
drop). Since ``g(end) − mean_t g(t) = Σ_s δ(s) · (s − t0) / T`` over the increments δ(s) at
times s, each mechanism's share of the gap between a trial's end and its mean is exact.

Two ends: the latent path the table scores (the last tick before the outcome) and the trust
the probe is drawn from (after the trial's end events).

Run:  .venv/bin/python bench/endgame.py [--generator participants] [--commands 22] [--participants 12]
"""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.participants import player as P  # noqa: E402
from app.participants import trust as T  # noqa: E402
from app.validity import participants as VP  # noqa: E402
from app.validity import validation as V  # noqa: E402
from bench.cells import cell_parser  # noqa: E402

#: the player whose view is being decided on, and its view time (None between decisions)
_NOW: dict[str, Any] = {"player": None, "t": 0.0}
#: per player: (time, robot, mechanism, delta)
LOG: dict[int, list[tuple[float, str, str, float]]] = defaultdict(list)


def _instrument() -> None:
    relax, event, decide = T.LatentTrust.relax, T.LatentTrust.event, P.TrialPlayer.decide
    play = VP._play

    def relax_logged(self: T.LatentTrust, dt: float, pointless: Any = ()) -> None:
        before = dict(self.level)
        pointless = list(pointless)
        relax(self, dt, pointless)
        pl = _NOW["player"]
        if pl is None or dt <= 0:
            return
        s = self.settings
        keep = np.exp(-dt / s.relax_time)
        for r in self.robots:
            relaxed = self._clip(self.set_point + (before[r] - self.set_point) * keep)
            LOG[id(pl)].append((_NOW["t"], r, "relaxation", relaxed - before[r]))
            LOG[id(pl)].append((_NOW["t"], r, "pointless drain", self.level[r] - relaxed))

    def event_logged(self: T.LatentTrust, robot: str, kind: str) -> float:
        before = self.level[robot]
        out = event(self, robot, kind)
        pl = _NOW["player"]
        if pl is not None:
            LOG[id(pl)].append((_NOW["t"], robot, kind, out - before))
        elif _NOW.get("playing") is not None:  # the validity drop, placed outside decide()
            LOG[id(_NOW["playing"])].append((_NOW["t"], robot, "validity drop", out - before))
        return out

    def decide_logged(self: P.TrialPlayer, view: dict[str, Any]) -> list:
        _NOW["player"], _NOW["t"] = self, float(view["time"])
        try:
            return decide(self, view)
        finally:
            _NOW["player"] = None

    def play_logged(person: Any, *args: Any, **kw: Any) -> Any:
        orig_start = person.start_trial

        def start(*a: Any, **k: Any) -> Any:
            pl = orig_start(*a, **k)
            _NOW["playing"] = pl
            return pl

        person.start_trial = start
        try:
            return play(person, *args, **kw)
        finally:
            person.start_trial = orig_start
            _NOW["playing"] = None

    T.LatentTrust.relax = relax_logged  # type: ignore[method-assign]
    T.LatentTrust.event = event_logged  # type: ignore[method-assign]
    P.TrialPlayer.decide = decide_logged  # type: ignore[method-assign]
    VP._play = play_logged


def main() -> None:
    ap = cell_parser(__doc__, "participants", 22)
    a = ap.parse_args()
    players: list[P.TrialPlayer] = []
    init = P.TrialPlayer.__init__

    def init_logged(self: P.TrialPlayer, *args: Any, **kw: Any) -> None:
        init(self, *args, **kw)
        players.append(self)

    P.TrialPlayer.__init__ = init_logged  # type: ignore[method-assign]
    _instrument()
    spec = V.CellSpec(a.generator, a.commands, participants=a.participants, seed=a.seed)
    data = V.cell_data(spec)
    main_players = [pl for pl in players if pl.condition == "main"]
    main_players = main_players[-a.participants * spec.trials :]  # the cell's, after calibration
    by_trial = [tr for p in data.people for tr in p.trials]
    assert len(by_trial) == len(main_players)
    share: dict[str, list[float]] = defaultdict(list)
    share_probe: dict[str, list[float]] = defaultdict(list)
    last30: dict[str, list[float]] = defaultdict(list)
    whole: dict[str, list[float]] = defaultdict(list)
    gaps, gaps_probe, ends, means, starts, pointless_time, pointless_last30 = (
        [],
        [],
        [],
        [],
        [],
        [],
        [],
    )
    lost = 0
    for pl, tr in zip(main_players, by_trial, strict=True):
        t0, t1 = tr.log.start, tr.log.end
        span = t1 - t0
        lost += int((pl.outcome or {}).get("result") != "success")
        times = np.array([t for t, _ in pl.trust_log])
        w = np.diff(np.append(times, t1))  # each tick's value holds until the next
        for r in ("R1", "R2"):
            g = np.array([v[r] for _, v in pl.trust_log])
            mean = float(w @ g / w.sum())
            end_path = float(g[-1])
            steps = [(t, m, d) for t, rr, m, d in LOG[id(pl)] if rr == r]
            end_probe = end_path + sum(d for t, m, d in steps if t >= t1)
            means.append(mean)
            ends.append(end_path)
            starts.append(float(g[0]))
            gaps.append(end_path - mean)
            gaps_probe.append(end_probe - mean)
            # the path at tick i is the level after tick i's changes: an increment at tick i
            # counts toward g(s) for s >= t_i, so its weight is the share of time before t_i
            cum = np.concatenate(([0.0], np.cumsum(w)))
            acc: dict[str, float] = defaultdict(float)
            acc_p: dict[str, float] = defaultdict(float)
            for t, m, d in steps:
                if t >= t1:  # the trial's end events: after the path the table scores
                    acc_p[m] += d
                    continue
                i = int(np.searchsorted(times, t, side="left"))
                frac = cum[i] / w.sum()
                acc[m] += d * frac
                acc_p[m] += d * frac
                whole[m].append(d)
                if t >= t1 - 30:
                    last30[m].append(d)
            for m in {*acc, *acc_p, *whole}:
                share[m].append(acc.get(m, 0.0))
                share_probe[m].append(acc_p.get(m, 0.0))
            n_pl = sum(
                1 for t, rr, m, d in LOG[id(pl)] if rr == r and m == "pointless drain" and d < 0
            )
            pointless_time.append(n_pl * pl._dt / span)
            n_pl30 = sum(
                1
                for t, rr, m, d in LOG[id(pl)]
                if rr == r and m == "pointless drain" and d < 0 and t >= t1 - 30
            )
            pointless_last30.append(n_pl30 * pl._dt / min(30.0, span))
    n = len(gaps)
    print(
        f"{a.generator} at {a.commands} commands/trial, seed {a.seed}: {n} robot-trials, "
        f"{lost} of {len(main_players)} trials lost"
    )
    print(
        f"latent: start {np.mean(starts):.3f}, mean {np.mean(means):.3f}, "
        f"end of path {np.mean(ends):.3f}, probe's trust {np.mean(ends) + np.mean(gaps_probe) - np.mean(gaps):.3f}"
    )
    print(
        f"end of path − mean {np.mean(gaps):+.3f}; probe's trust − mean {np.mean(gaps_probe):+.3f}"
    )
    print(
        f"share of time a robot looks pointless: whole trial {np.mean(pointless_time):.0%}, "
        f"last 30 s {np.mean(pointless_last30):.0%}"
    )
    print(
        f"{'mechanism':<18} {'→ end−mean':>11} {'→ probe−mean':>13} {'sum/trial':>10} {'last 30 s':>10}"
    )
    for m in sorted(share, key=lambda m: np.sum(share_probe[m])):
        tot = float(np.sum(share[m])) / n
        totp = float(np.sum(share_probe[m])) / n
        print(
            f"{m:<18} {tot:>+11.3f} {totp:>+13.3f} {np.sum(whole[m]) / n:>+10.3f} "
            f"{np.sum(last30.get(m, [0.0])) / n:>+10.3f}"
        )


if __name__ == "__main__":
    main()
