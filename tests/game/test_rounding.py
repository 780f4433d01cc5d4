"""`round3` / `round4` give `round(x, 3)` / `round(x, 4)`'s double for every float (bit for bit,
the sign of a zero included), and a trial's views are the same bytes with them as with `round`."""

from __future__ import annotations

import random
import struct

import orjson
import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.game import view_cache, views
from app.game.engine import Game
from app.game.rounding import round3, round4
from app.game.scenario import generate_scenario
from app.game.scripted_human import ScriptedHuman
from app.game.settings import DEFAULT_SETTINGS

ROUNDINGS = ((round3, 3), (round4, 4))


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _assert_same(fast, digits: int, x: float) -> None:
    got, want = fast(x), round(x, digits)
    assert type(got) is type(want)
    if want != want:  # NaN
        assert got != got
    else:
        assert _bits(got) == _bits(want), (x, got, want)


@pytest.mark.parametrize(("fast", "digits"), ROUNDINGS)
@given(x=st.floats(allow_nan=True, allow_infinity=True))
def test_the_same_double_as_round_for_any_float(fast, digits, x):
    _assert_same(fast, digits, x)


@pytest.mark.parametrize(("fast", "digits"), ROUNDINGS)
def test_the_same_double_at_and_beside_every_kind_of_half_way_point(fast, digits):
    """Ties and near-ties (where the fast path must give way), zeros, tiny, huge and negative
    values, and the positions and times a view holds."""
    rng = random.Random(digits)
    scale = 10**digits
    xs = [0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-5, 2.675, 1.0005, 0.5 / scale, 1e20]
    xs += [float("inf"), float("-inf"), float("nan"), 2.0**32 / scale, 2.0**32 / scale * 0.999]
    # exact ties in binary (odd / 2**(digits + 1)), which round breaks to even
    xs += [(2 * j + 1) / 2 ** (digits + 1) for j in range(-1000, 100_000)]
    for _ in range(100_000):
        k = rng.randrange(0, 10**7)
        half = (k + 0.5) / scale
        xs.append(half)
        xs.append(half + rng.choice([-1, 1]) * rng.random() * 1e-9)
        xs.append(half * (1 + rng.choice([-1, 1]) * 2e-16))  # a few units in the last place
        xs.append(rng.uniform(-1.0, 100.0))
        xs.append(rng.uniform(0.0, 1.0) / scale)
    for x in xs:
        _assert_same(fast, digits, x)


def _trial_view_texts(seed: int) -> list[bytes]:
    """The JSON of the view and of its patch after every tick of a scripted trial."""
    game = Game(
        generate_scenario(seed, DEFAULT_SETTINGS), DEFAULT_SETTINGS, {"R1": 0.6, "R2": 0.3}, seed
    )
    human = ScriptedHuman(seed)
    version, view, _ = game.human_view_patch(None)
    texts = [orjson.dumps(view)]
    if seed % 2:
        game.set_repair("R1", {"show_critical_states"})  # the gas's density shown every tick
    while game.outcome is None:
        game.step(human.decide(game.human_view()))
        version, view, patch = game.human_view_patch(version)
        texts.append(orjson.dumps(patch))
        texts.append(orjson.dumps(view))
    return texts


@pytest.mark.parametrize("seed", [0, 5, 8, 21])
def test_a_trials_views_are_the_same_bytes_as_with_round(seed, monkeypatch):
    fast = _trial_view_texts(seed)
    for module in (view_cache, views):
        if hasattr(module, "round3"):
            monkeypatch.setattr(module, "round3", lambda x: round(x, 3))
        monkeypatch.setattr(module, "round4", lambda x: round(x, 4))
    reference = _trial_view_texts(seed)
    assert len(fast) == len(reference) > 100
    assert fast == reference
