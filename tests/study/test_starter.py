"""``sartrust protocol new``: the starter protocol loads, and its comments are real settings
holding the defaults they claim."""

from __future__ import annotations

import re

import pytest

from app.study.protocol import Protocol, load_protocol, parse_protocol
from app.study.protocol.starter import starter_text


def uncommented(text: str) -> str:
    """The starter with every commented-out setting line switched on (prose stays a comment)."""
    lines = []
    for line in text.splitlines():
        m = re.match(r"^(\s*)# (\s*)(.*)$", line)
        if m and (re.match(r"[a-z_]+:|- ", m.group(3)) or len(m.group(2)) >= 2):
            line = m.group(1) + m.group(2) + m.group(3)
        lines.append(line)
    return "\n".join(lines) + "\n"


def test_new_writes_a_protocol_the_loader_accepts(tmp_path, sartrust_here):
    done = sartrust_here("protocol", "new", "pilot-2027", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    protocol = load_protocol(tmp_path / "pilot-2027.yaml")
    assert protocol.name == "pilot-2027"
    # what it leaves out is the paper's study
    assert protocol.main == Protocol().main and protocol.game == Protocol().game
    checked = sartrust_here("protocol", "check", "pilot-2027.yaml", cwd=tmp_path)
    assert checked.returncode == 0 and "valid" in checked.stdout


def test_every_commented_setting_is_real_and_holds_the_default():
    text = uncommented(starter_text("x", "x.yaml"))
    assert text.count("\n") == starter_text("x", "x.yaml").count("\n")
    p = parse_protocol(text, "x.yaml")
    d = Protocol()
    assert (p.game, p.trust, p.autonomy, p.practice, p.main) == (
        d.game, d.trust, d.autonomy, d.practice, d.main,
    )  # fmt: skip
    assert (p.completion, p.withdrawal) == (d.completion, d.withdrawal)
    # the optional blocks the comments offer switch on
    assert p.demographics.enabled and p.trust_probe.enabled and p.nasa_tlx.enabled
    assert p.attention_checks.enabled


def test_new_refuses_to_overwrite_and_bad_names(tmp_path, sartrust_here):
    (tmp_path / "mine.yaml").write_text("keep me\n")
    done = sartrust_here("protocol", "new", "mine", cwd=tmp_path)
    assert done.returncode == 2 and "exists" in done.stderr
    assert (tmp_path / "mine.yaml").read_text() == "keep me\n"
    bad = sartrust_here("protocol", "new", "Not A Name", cwd=tmp_path)
    assert bad.returncode == 2 and "not a protocol name" in bad.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.yaml"]


@pytest.mark.parametrize("name", ["../escape", "", "x" * 64, "-lead"])
def test_names_that_are_not_file_safe_are_refused(name):
    with pytest.raises(ValueError, match="not a protocol name"):
        starter_text(name, "f.yaml")
