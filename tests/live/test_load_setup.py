"""The load benchmarks' server environment names real settings and sets them: an unknown
``SARTRUST_`` variable is ignored without a word, which would quietly measure another server."""

from __future__ import annotations

import os

from app.web.config import Settings
from bench.load_setup import server_env


def _value(settings: Settings, variable: str) -> object:
    path = variable.removeprefix("SARTRUST_").lower().split("__")
    value: object = settings
    for name in path:
        value = getattr(value, name)
    return value


def test_every_variable_changes_the_setting_it_names(monkeypatch):
    for name in [v for v in os.environ if v.startswith("SARTRUST_")]:
        monkeypatch.delenv(name)
    default = Settings()
    env = server_env(40, 7)
    for name, text in env.items():
        monkeypatch.setenv(name, text)
    loaded = Settings()
    for name, text in env.items():
        was, now = _value(default, name), _value(loaded, name)
        assert now != was and now == type(was)(text), name
    assert loaded.live.demo_max_trials == 50 and loaded.live.checkpoint_ticks == 7
