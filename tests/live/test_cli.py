"""`sartrust serve` / `sartrust db` argument handling (the server itself: test_restart.py)."""

from __future__ import annotations

from app.cli import main
from app.live.cli import _settings, build_parser


def test_serve_flags_map_onto_settings(tmp_path):
    protocol = tmp_path / "p.yaml"
    protocol.write_text("name: x\n")
    args = build_parser("serve").parse_args(
        ["--db", "sqlite:///x.sqlite", "--protocol", str(protocol), "--time-scale", "4",
         "--restart-policy", "replace", "--pause-limit", "9"]
    )  # fmt: skip
    settings = _settings(args)
    assert settings.database_url == "sqlite:///x.sqlite"
    assert settings.protocol == protocol
    assert settings.live.time_scale == 4
    assert settings.live.restart_policy == "replace"
    assert settings.live.pause_limit == 9


def test_serve_refuses_a_missing_protocol_and_a_bad_time_scale(tmp_path, capsys):
    assert main(["serve", "--protocol", str(tmp_path / "missing.yaml")]) == 2
    assert "not found" in capsys.readouterr().err
    assert main(["serve", "--time-scale", "-1"]) == 2
    assert "time_scale" in capsys.readouterr().err
