"""Fuzzing the websocket edge (seeded, bounded): any message built from the protocol's models,
or mutated from one, is parsed or refused with a ProtocolError, and whatever is accepted steps a
game whose view still encodes (the chain by which one message once stopped a trial)."""

from __future__ import annotations

import json

import orjson
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from app.data.models import TrialStatus
from app.game.engine import Game
from app.game.scenario import generate_scenario
from app.game.settings import GameSettings
from app.live.rooms import messages as p
from app.live.rooms.input_gate import check_participant_input
from app.live.settings import LiveSettings

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner,
                                                                max_size=3),
    max_leaves=6,
)  # fmt: skip
numbers = st.integers(min_value=-(2**70), max_value=2**70) | st.sampled_from(
    [0, 1, 6, 999, 1000, 2**31 - 1, 2**31, 2**63, 2**64, -1]
)
fields = st.sampled_from(["move", "search", "treat", "shut_gas", "extinguish", "carry",
                          "inquire", "instruct", "set_autonomy", "set_repair", "x"])  # fmt: skip
inputs = st.fixed_dictionaries(
    {"kind": fields},
    optional={
        "target": numbers | st.sampled_from(["shelter", "3", True]) | json_values,
        "building": numbers | json_values,
        "robot": st.sampled_from(["R1", "R2", "R9", "", "R1\x00"]) | st.text(max_size=20),
        "level": numbers | st.floats(),
    },
)
messages = st.fixed_dictionaries(
    {"v": st.sampled_from([1, 1, 1, True, 1.0, 2]), "type": st.sampled_from(["input", "ping", "x"])},
    optional={"seq": numbers | st.sampled_from(["101", True, 1.5]), "input": inputs | json_values},
)  # fmt: skip


def _game() -> Game:
    gs = GameSettings()
    return Game(generate_scenario(3, gs), gs, {"R1": 0.9, "R2": 0.1}, 3)


@seed(20261216)
@pytest.mark.slow
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(message=messages, extra=st.text(max_size=40))
def test_any_message_is_parsed_or_refused_and_what_is_accepted_steps_the_game(message, extra):
    texts = [json.dumps(message), extra]  # stdlib: integers of any size, as a client may
    for text in texts:
        try:
            msg = p.parse_client_message(text)
            if isinstance(msg, p.InputMessage):
                inp = check_participant_input(
                    msg,
                    status=TrialStatus.RUNNING,
                    last_seq=0,
                    n_inputs=0,
                    n_waiting=0,
                    live=LiveSettings(),
                )
        except p.ProtocolError as err:
            assert err.code in p.ERROR_CODES and err.message
            continue
        if isinstance(msg, p.PingMessage):
            continue
        assert type(msg.seq) is int and 1 <= msg.seq <= p.MAX_SEQ
        game = _game()
        for _ in range(3):
            game.step([inp])
        orjson.dumps(game.human_view(), option=orjson.OPT_NON_STR_KEYS)  # never raises
