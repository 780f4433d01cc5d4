"""``sartrust check``: what it finds in good and bad configurations, and that it changes
nothing."""

from __future__ import annotations

import subprocess
from collections.abc import Callable

import pytest

from tests.live.server_process import REPO

KEY = "k" * 48


@pytest.fixture
def check(sartrust_here) -> Callable[..., subprocess.CompletedProcess[str]]:
    """``check(*args, env=None, cwd=None)``: ``sartrust check`` in this process, in ``cwd``
    (the checkout by default), with ``env`` and no other ``SARTRUST_`` variables
    (``sartrust_here`` of tests/conftest.py)."""
    return lambda *args, env=None, cwd=None: sartrust_here("check", *args, env=env, cwd=cwd or REPO)


def lines(done: subprocess.CompletedProcess) -> dict[str, tuple[str, str]]:
    """{what: (level, detail)} of each finding line."""
    out = {}
    for line in done.stdout.splitlines():
        parts = line.split(None, 1)
        if len(parts) == 2 and parts[0] in ("ok", "warn", "FIX"):
            what, _, detail = parts[1].partition("  ")
            out[what.strip()] = (parts[0], detail.strip())
    return out


def test_a_production_configuration_passes(tmp_path, migrated_database, check):
    database = migrated_database  # what `sartrust db upgrade` makes (tests/data/test_schema.py)
    env = {
        "SARTRUST_ENVIRONMENT": "production", "SARTRUST_SECRET_KEY": KEY,
        "SARTRUST_PUBLIC_URL": "https://study.example.org",
    }  # fmt: skip
    done = check("--db", database, "--forwarded-allow-ips", "127.0.0.1", env=env)
    found = lines(done)
    assert done.returncode == 0, done.stdout
    assert found["secret key"][0] == "ok"
    assert found["database"][0] == "ok" and "reachable and writable" in found["database"][1]
    assert "this version's" in found["database"][1]
    assert found["proxy"] == ("ok", "forwarded headers believed from 127.0.0.1")
    assert found["protocol"][0] == "ok" and found["shipped protocols"][0] == "ok"
    assert found["clock"][0] in ("ok", "warn")
    if database.startswith("postgresql"):
        assert found["database clock"][0] in ("ok", "warn")
    else:
        assert found["disk space"][0] in ("ok", "warn")


def test_what_to_fix_is_named_and_nothing_is_changed(tmp_path, check):
    (tmp_path / "bad.yaml").write_text("name: b\nmain:\n  trials_per_condition: 0\n")
    env = {"SARTRUST_ENVIRONMENT": "production", "SARTRUST_PUBLIC_URL": "https://x.example"}
    db = f"sqlite:///{tmp_path / 'new.sqlite'}"
    done = check("--db", db, "--protocol", str(tmp_path / "bad.yaml"), env=env, cwd=tmp_path)
    assert done.returncode == 1
    found = lines(done)
    assert found["secret key"][0] == "FIX" and "SARTRUST_SECRET_KEY" in found["secret key"][1]
    assert found["proxy"][0] == "FIX" and "--forwarded-allow-ips" in found["proxy"][1]
    assert found["protocol"][0] == "FIX" and "bad.yaml:3" in found["protocol"][1]
    assert found["database"][0] == "ok" and "does not exist yet" in found["database"][1]
    assert "3 to fix" in done.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]  # no database made


@pytest.mark.slow
def test_an_unreachable_database_and_bad_settings(tmp_path, check):
    done = check("--db", "postgresql+psycopg://nobody@127.0.0.1:1/none")
    assert done.returncode == 1
    level, detail = lines(done)["database"]
    assert level == "FIX" and "cannot be reached" in detail
    bad = check(env={"SARTRUST_LIVE__TIME_SCALE": "fast"})
    assert bad.returncode == 1
    assert lines(bad)["configuration"][0] == "FIX" and "time_scale" in bad.stdout
    missing = check("--db", f"sqlite:///{tmp_path / 'no' / 'such' / 'x.sqlite'}")
    assert lines(missing)["database"][0] == "FIX" and "does not exist" in missing.stdout
