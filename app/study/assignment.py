"""Counterbalancing and scenarios: the balanced Latin square of condition orders, the order a
newcomer gets, and everything drawn for one participant from their seed. Pure and seeded."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from app.constants import SEED_MAX, SeedStream
from app.study.protocol import Protocol


def latin_square(n: int) -> list[tuple[int, ...]]:
    """A balanced Latin square (Williams design) of n conditions: every condition in every
    position equally often, and every ordered pair of neighbours equally often. n rows for even
    n; 2n rows (the square and its mirror) for odd n."""
    if n < 1:
        raise ValueError("need at least one condition")
    # the standard first row 0, 1, n-1, 2, n-2, ...; row r adds r (mod n)
    first = [0] + [((j + 1) // 2) if j % 2 else (n - j // 2) % n for j in range(1, n)]
    rows = [tuple((c + r) % n for c in first) for r in range(n)]
    if n % 2 and n > 1:
        rows += [tuple(reversed(row)) for row in rows]
    return rows


def condition_orders(protocol: Protocol) -> list[tuple[str, ...]]:
    ids = [c.id for c in protocol.main.conditions]
    return [tuple(ids[i] for i in row) for row in latin_square(len(ids))]


def choose_order_row(n_rows: int, completed: Sequence[int], active: Sequence[int]) -> int:
    """The order for a newcomer: the row with the fewest completed plus active participants.

    Counting only participants who completed or are still active means a dropout's row becomes
    the least used again, so it goes to the next newcomer. Ties go to the lowest row.
    """
    if len(completed) != n_rows or len(active) != n_rows:
        raise ValueError("one count per row")
    load = [completed[r] + active[r] for r in range(n_rows)]
    return min(range(n_rows), key=lambda r: (load[r], r))


@dataclass(frozen=True, slots=True)
class Assignment:
    """Everything drawn for one participant, from their seed and counterbalancing row."""

    seed: int
    order_row: int
    condition_order: tuple[str, ...]
    practice_autonomy: dict[str, float]
    practice_seeds: tuple[int, ...]  # one scenario per possible practice trial
    scenario_seeds: tuple[int, ...]  # the main phase's scenarios, the same in every condition
    trial_seeds: dict[str, tuple[int, ...]]  # per condition, the scenarios in play order
    #: the team name shown for each condition (counterbalanced apart from the condition and
    #: its order: `team_labels`); empty: each condition's own label (records made before)
    labels: dict[str, str] = field(default_factory=dict)
    label_row: int = 0

    def to_dict(self) -> dict:
        return {
            "labels": dict(self.labels),
            "label_row": self.label_row,
            "seed": self.seed,
            "order_row": self.order_row,
            "condition_order": list(self.condition_order),
            "practice_autonomy": dict(self.practice_autonomy),
            "practice_seeds": list(self.practice_seeds),
            "scenario_seeds": list(self.scenario_seeds),
            "trial_seeds": {k: list(v) for k, v in self.trial_seeds.items()},
        }

    @classmethod
    def from_dict(cls, data: Mapping) -> Assignment:
        return cls(
            seed=int(data["seed"]),
            order_row=int(data["order_row"]),
            condition_order=tuple(data["condition_order"]),
            practice_autonomy={k: float(v) for k, v in data["practice_autonomy"].items()},
            practice_seeds=tuple(int(s) for s in data["practice_seeds"]),
            scenario_seeds=tuple(int(s) for s in data["scenario_seeds"]),
            trial_seeds={k: tuple(int(s) for s in v) for k, v in data["trial_seeds"].items()},
            labels={str(k): str(v) for k, v in (data.get("labels") or {}).items()},
            label_row=int(data.get("label_row", 0)),
        )


def team_labels(protocol: Protocol, label_row: int) -> dict[str, str]:
    """The team name each condition goes by for a participant of `label_row`.

    With ``main.label_order: counterbalanced`` the protocol's labels are rotated over the
    conditions (row r: condition i is called label (i + r) mod k), so over k rows every label
    names every condition equally often and no name stands for a condition; ``fixed``: each
    condition's own label."""
    conditions = protocol.main.conditions
    names = [c.label for c in conditions]
    k = len(names)
    shift = label_row % k if protocol.main.label_order == "counterbalanced" else 0
    return {c.id: names[(i + shift) % k] for i, c in enumerate(conditions)}


def choose_label_row(load: Sequence[int]) -> int:
    """The label row of a newcomer: of the participants of their condition order (completed
    or active, as for the order), the row fewest have; ties go to the lowest. Labels are so
    crossed with the orders and balanced over completers."""
    return min(range(len(load)), key=lambda r: (load[r], r))


def make_assignment(
    protocol: Protocol, seed: int, order_row: int, label_row: int = 0
) -> Assignment:
    """Draw a participant's practice robots, practice and main scenarios and trial orders."""
    orders = condition_orders(protocol)
    if not 0 <= order_row < len(orders):
        raise ValueError(f"order row {order_row} outside 0..{len(orders) - 1}")
    rng = np.random.default_rng([int(seed), int(SeedStream.ASSIGNMENT)])
    high, low = protocol.practice.autonomies
    swap = protocol.practice.randomise_robots and bool(rng.integers(2))
    practice_autonomy = {"R1": low, "R2": high} if swap else {"R1": high, "R2": low}
    n_main = protocol.main.trials_per_condition
    n_practice = protocol.practice.max_trials
    if protocol.main.scenario_seeds is not None:
        main_seeds = tuple(int(s) for s in protocol.main.scenario_seeds)
        practice = rng.choice(SEED_MAX, size=n_practice + n_main, replace=False)
        practice_seeds = tuple(int(s) for s in practice if int(s) not in main_seeds)[:n_practice]
    else:
        drawn = rng.choice(SEED_MAX, size=n_practice + n_main, replace=False)
        practice_seeds = tuple(int(s) for s in drawn[:n_practice])
        main_seeds = tuple(int(s) for s in drawn[n_practice:])
    trial_seeds = {
        c.id: tuple(main_seeds[i] for i in rng.permutation(n_main))
        for c in protocol.main.conditions
    }
    return Assignment(
        seed=int(seed),
        order_row=order_row,
        condition_order=orders[order_row],
        practice_autonomy=practice_autonomy,
        practice_seeds=practice_seeds,
        scenario_seeds=main_seeds,
        trial_seeds=trial_seeds,
        labels=team_labels(protocol, label_row),
        label_row=label_row,
    )


__all__ = [
    "Assignment",
    "choose_label_row",
    "choose_order_row",
    "condition_orders",
    "latin_square",
    "make_assignment",
    "team_labels",
]
