"""Protocol files are read by a bounded safe loader: every malformed, hostile or too deep file
is refused as ``file:line: reason`` (never another exception), and an uploaded one is checked
in a process of its own with a time limit (``app/study/protocol/loader.py``, ``isolated.py``)."""

from __future__ import annotations

import os
import re
import time

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.study.protocol import ProtocolError, parse_protocol
from app.study.protocol.isolated import (
    IsolatedTimeout,
    check_isolated,
    run_isolated,
)
from app.study.protocol.loader import MAX_DEPTH, PROTOCOL_DIR

REFUSAL = re.compile(r"^f\.yaml:[1-9]\d*: \S")
SHIPPED = (PROTOCOL_DIR / "li-zhang-2024.yaml").read_text()


def alias_bomb(levels: int = 9) -> str:
    """The review's file: each level a list of nine aliases of the one before (9^levels)."""
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    return "name: bomb\n" + "\n".join(lines) + "\n"


def refusal(text: str) -> ProtocolError:
    with pytest.raises(ProtocolError) as caught:
        parse_protocol(text, "f.yaml")
    assert REFUSAL.match(str(caught.value)), str(caught.value)
    return caught.value


@pytest.mark.parametrize(
    ("text", "line", "reason"),
    [
        (alias_bomb(), None, "values once its aliases are expanded"),
        ("name: !!python/object/apply:os.system ['true']\n", 1, "!!python/object/apply"),
        ("a: 1\nname: !!python/name:os.system\n", 2, "!!python/name:os.system"),
        ("name: !!python/object:app.study.protocol.Protocol {}\n", 1, "not allowed"),
        ("name: x\ndescription: !custom 3\n", 2, "tag '!custom' is not allowed"),
        ("name: !!binary aGVsbG8=\n", 1, "!!binary"),
        ("name: !!set {a, b}\n", 1, "!!set"),
        ("name: x\nd: " + "[" * 5000 + "]" * 5000 + "\n", 2, f"more than {MAX_DEPTH} levels"),
        ("name: x\nd: " + "{a: " * 2000 + "1" + "}" * 2000 + "\n", 2, "levels deep"),
        ("".join("  " * i + f"k{i}:\n" for i in range(60)), None, "levels deep"),
        ("".join("  " * i + "-\n" for i in range(60)), None, "levels deep"),
        ("a: &a [*a]\n", 1, "an alias refers to a value that contains it"),
        ("a: [" + ", ".join(["*x"] * 3) + "]\n", 1, "not valid YAML"),
        ("x: " + "*a, " * 300 + "\n", 1, "not valid YAML"),
        ("a: &a 1\nb: [" + ", ".join(["*a"] * 201) + "]\n", 2, "more than 200 aliases"),
        ("name: 2024-13-45\n", 1, "not valid YAML"),
        ("\t- x\n", 1, "not valid YAML"),
        ("", 1, "the file is empty"),
        ("# " + "x" * 256_000 + "\n", 1, "larger than 256 kB"),
        ("- a\n- b\n", 1, "a protocol is a mapping of sections"),
        ("name: a\nname: b\n", 2, "duplicate key 'name'"),
        ("? [a, b]\n: 1\n", 1, "not valid YAML"),
    ],
)
def test_a_hostile_or_malformed_file_is_refused_with_file_line_reason(text, line, reason):
    error = refusal(text)
    assert reason in error.reason
    if line is not None:
        assert error.line == line


def test_the_alias_bomb_is_refused_before_anything_walks_its_tree():
    # 9^9 values expanded; the graph walk touches each of its 90 nodes once (a count, not a
    # time limit: the review's 1.8 kB file held a thread for 43 s)
    text = alias_bomb(9)
    assert len(text) < 2000
    error = refusal(text)
    assert error.line is not None and error.line <= 10


def test_aliases_and_merge_keys_within_bounds_still_work():
    text = SHIPPED.replace("name: li-zhang-2024", "name: with-aliases") + (
        "\nx-common: &low {low: 0 - Not at all, high: 10 - Completely}\n"
    )
    with pytest.raises(ProtocolError, match="unknown setting 'x-common'"):
        parse_protocol(text, "f.yaml")  # the anchor parses; the extra section is refused
    merged = SHIPPED.replace(
        "  trust:                     # after practice, once per robot\n",
        "  trust:                     # after practice, once per robot\n    <<: &t {min: 0}\n",
    )
    assert parse_protocol(merged, "f.yaml").name == "li-zhang-2024"


# -- generated files -----------------------------------------------------------------------
scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**70), 2**70), st.floats(allow_nan=True),
    st.text(max_size=20),
)  # fmt: skip
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=30,
)
TAGS = ["!!python/object/apply:os.system", "!!python/name:os.getcwd", "!x", "!!binary", "!!set",
        "!!omap", "!!str", "!!int", "!!float", "!<tag:yaml.org,2002:python/tuple>", "!"]  # fmt: skip
PIECES = ["&a ", "*a", "*b", "&b ", "[", "]", "{", "}", ": ", "- ", "\n", "  ", "? ", "'", '"',
          "#", "|", ">", "\t", "\x00", "\ufeff", "%YAML 1.1\n", "---\n", "...\n", "<<: *a\n"]  # fmt: skip


@st.composite
def yaml_files(draw: st.DrawFn) -> str:
    """A YAML text: a dump of random data or of the shipped protocol, then mutated with tags,
    anchors, aliases, brackets, deletions and duplications of lines."""
    if draw(st.booleans()):
        text = yaml.safe_dump(draw(values), allow_unicode=draw(st.booleans()))
    else:
        text = SHIPPED
    lines = text.split("\n")
    for _ in range(draw(st.integers(0, 6))):
        kind = draw(st.sampled_from(["insert", "tag", "delete", "duplicate", "nest"]))
        lines = lines or [""]
        at = draw(st.integers(0, max(0, len(lines) - 1)))
        if kind == "insert":
            col = draw(st.integers(0, len(lines[at])))
            piece = draw(st.sampled_from(PIECES))
            lines[at] = lines[at][:col] + piece + lines[at][col:]
        elif kind == "tag" and ": " in lines[at]:
            key, _, rest = lines[at].partition(": ")
            lines[at] = f"{key}: {draw(st.sampled_from(TAGS))} {rest}"
        elif kind == "delete" and lines:
            del lines[at]
        elif kind == "duplicate" and lines:
            lines.insert(at, lines[at])
        elif kind == "nest":
            depth = draw(st.integers(1, 200))
            lines.insert(at, "z: " + "[" * depth + "]" * depth)
    return "\n".join(lines)


@pytest.mark.slow
@settings(max_examples=300, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
@given(yaml_files())
def test_every_generated_file_parses_or_is_refused_with_file_line_reason(text):
    try:
        protocol = parse_protocol(text, "f.yaml")
    except ProtocolError as exc:
        assert REFUSAL.match(str(exc)), str(exc)
        assert exc.line is not None and 1 <= exc.line <= text.count("\n") + 1
    else:
        assert protocol.name


# -- in a process of its own ----------------------------------------------------------------
def test_the_check_in_its_own_process_gives_the_same_answers():
    protocol = check_isolated(SHIPPED, "f.yaml")
    assert protocol == parse_protocol(SHIPPED, "f.yaml")
    with pytest.raises(ProtocolError) as caught:
        check_isolated(alias_bomb(), "f.yaml")
    assert str(caught.value) == str(refusal(alias_bomb()))


def test_a_check_over_its_time_is_killed():
    import psutil

    # the check is a child of multiprocessing's fork server, itself a child of this process
    before = {p.pid for p in psutil.Process().children(recursive=True)}
    started = time.monotonic()
    with pytest.raises(IsolatedTimeout, match=r"longer than 0\.5 s"):
        run_isolated(time.sleep, 3600, timeout=0.5)
    assert time.monotonic() - started < 3600
    left = [p for p in psutil.Process().children(recursive=True) if p.pid not in before]

    def helper(p: psutil.Process) -> bool:  # the fork server or multiprocessing's resource
        try:  # tracker, children of this process that live as long as it does; a forked check
            # has the fork server's command line but is the fork server's child, not ours
            line = " ".join(p.cmdline())
            return p.ppid() == os.getpid() and ("forkserver" in line or "resource_tracker" in line)
        except psutil.NoSuchProcess:
            return False

    alive = [p for p in left if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
    assert not [p for p in alive if not helper(p)]
