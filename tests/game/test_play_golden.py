"""`sartrust play` prints exactly the recorded summaries for seeds 0–49 (and writes the same
events CSV): a guard that refactoring the engine changes no trial, event for event.

The recorded file is the output of the command itself; regenerate it only for a deliberate
change of the game's rules (``SARTRUST_REGENERATE_GOLDEN=1 pytest tests/game/test_play_golden.py``)
and say why in the commit.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest

from app.cli import main

GOLDEN = Path(__file__).parent / "golden" / "play.txt"
SEEDS = range(50)
#: argument variants; the second also writes the events CSV, whose digest is recorded
VARIANTS = (
    (),
    ("--autonomy", "0.5,0.5", "--events-out"),
    ("--autonomy", "0.1,0.9", "--trust", "0.3,0.8"),
)

pytestmark = pytest.mark.slow


def _lines(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> list[str]:
    lines = []
    for seed in SEEDS:
        for variant in VARIANTS:
            args = ["play", "--seed", str(seed), *variant]
            csv = None
            if variant and variant[-1] == "--events-out":
                csv = tmp_path / f"events-{seed}.csv"
                args.append(str(csv))
            assert main(args) == 0
            out = capsys.readouterr().out
            label = " ".join(a for a in args if a != str(csv))
            lines.append(f"{label}\t{out.rstrip()}")
            if csv is not None:
                lines.append(f"{label} csv\t{hashlib.sha256(csv.read_bytes()).hexdigest()}")
    return lines


def test_play_output_is_the_recorded_one(tmp_path, capsys):
    lines = _lines(tmp_path, capsys)
    if os.environ.get("SARTRUST_REGENERATE_GOLDEN") == "1":
        GOLDEN.write_text("\n".join(lines) + "\n")
    recorded = GOLDEN.read_text().splitlines()
    assert len(recorded) == len(lines)
    for got, want in zip(lines, recorded, strict=True):
        assert got == want
