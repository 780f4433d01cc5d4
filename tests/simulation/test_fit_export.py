"""The analyst's path: `sartrust fit` on a simulated study's export as it comes."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from app.simulation.study import simulate_study
from app.study.protocol import load_protocol

from .test_simulate import SHORT, sartrust


def read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def write(path: Path, header: list[str], rows: list[dict[str, str]]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=header, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


@pytest.mark.slow
def test_fit_reads_an_export_as_it_comes_and_names_the_trials_it_left_out(tmp_path):
    protocol_file = tmp_path / "short.yaml"
    protocol_file.write_text(SHORT)
    db = tmp_path / "study.sqlite"
    simulate_study(load_protocol(protocol_file), f"sqlite:///{db}", 2, seed=4)
    out = tmp_path / "export"
    done = sartrust(
        "export", "--db", f"sqlite:///{db}", "--out", str(out), "--protocol", str(protocol_file)
    )
    assert done.returncode == 0, done.stderr

    done = sartrust(
        "fit", str(out / "events.csv"), "--trials", str(out / "trials.csv"),
        "--trust", str(out / "trust.csv"),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout)

    trials = read(out / "trials.csv")
    trust = read(out / "trust.csv")
    reported = {r["trial"] for r in trust}
    practice = {t["trial"] for t in trials if t["phase"] == "practice"}
    assert reported == practice  # no probe: only the practice games have reported trust
    left = [t["trial"] for t in trials if t["trial"] not in reported]
    assert left and got["trials_left_out"] == {t: ["R1", "R2"] for t in left}
    assert f"left out {len(left)} of {len(trials)} trials" in done.stderr
    assert ", ".join(left) in done.stderr

    # the trust-dynamics fit leaves out the same trials and says so the same way
    dyn = sartrust(
        "fit", str(out / "events.csv"), "--trials", str(out / "trials.csv"),
        "--trust", str(out / "trust.csv"), "--model", "trust-dynamics",
    )  # fmt: skip
    assert dyn.returncode == 0, dyn.stderr
    fitted = json.loads(dyn.stdout)
    assert fitted["model"] == "trust-dynamics" and fitted["people"] == len(practice)
    assert fitted["trials_left_out"] == {t: ["R1", "R2"] for t in left}
    assert f"left out {len(left)} of {len(trials)} trials" in dyn.stderr

    # the same fit as on files that hold only the games with reported trust
    kept = tmp_path / "kept"
    kept.mkdir()
    events = read(out / "events.csv")
    write(kept / "events.csv", ["trial", "time", "sender", "receiver", "type", "weight"],
          [e for e in events if e["trial"] in reported])  # fmt: skip
    write(kept / "trials.csv", ["trial", "start", "end"],
          [t for t in trials if t["trial"] in reported])  # fmt: skip
    write(kept / "trust.csv", ["trial", "receiver", "trust"], trust)
    alone = sartrust(
        "fit", str(kept / "events.csv"), "--trials", str(kept / "trials.csv"),
        "--trust", str(kept / "trust.csv"),
    )  # fmt: skip
    assert alone.returncode == 0 and alone.stderr == "", alone.stderr
    want = json.loads(alone.stdout)
    assert "trials_left_out" not in want
    got.pop("trials_left_out")
    assert got == want

    # a trust file in which no game has trust for every robot is refused, nothing printed
    write(
        kept / "r1.csv", ["trial", "receiver", "trust"], [r for r in trust if r["receiver"] == "R1"]
    )
    bad = sartrust(
        "fit", str(out / "events.csv"), "--trials", str(out / "trials.csv"),
        "--trust", str(kept / "r1.csv"),
    )  # fmt: skip
    assert bad.returncode == 2 and bad.stdout == ""
    assert "no trial has reported trust for every robot" in bad.stderr
