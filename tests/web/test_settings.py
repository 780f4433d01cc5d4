"""Server settings: a flag or variable that is given wins over the protocol, even at its default."""

from __future__ import annotations

import pytest

from app.live.cli import _settings, build_parser
from app.web.study import apply_protocol

PROTOCOL = "live: {time_scale: 10, pause_limit: 30}\n"


@pytest.fixture
def protocol_file(tmp_path):
    path = tmp_path / "fast.yaml"
    path.write_text(PROTOCOL)
    return path


def _serve(*argv: str):
    args = build_parser("serve").parse_args(list(argv))
    args.command = "serve"
    return apply_protocol(_settings(args))


def test_a_flag_equal_to_the_default_overrides_the_protocol(protocol_file):
    settings = _serve("--protocol", str(protocol_file), "--time-scale", "1")
    assert settings.live.time_scale == 1.0
    assert settings.live.pause_limit == 30.0  # not given: the protocol's


def test_without_flags_the_protocol_sets_the_live_knobs(protocol_file):
    settings = _serve("--protocol", str(protocol_file))
    assert (settings.live.time_scale, settings.live.pause_limit) == (10.0, 30.0)


def test_an_environment_variable_at_the_default_overrides_the_protocol(protocol_file, monkeypatch):
    monkeypatch.setenv("SARTRUST_LIVE__PAUSE_LIMIT", "120")  # the default value
    settings = _serve("--protocol", str(protocol_file), "--restart-policy", "replace")
    assert settings.live.pause_limit == 120.0
    assert settings.live.time_scale == 10.0
    assert settings.live.restart_policy == "replace"
