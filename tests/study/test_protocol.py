"""Protocol files: the default reproduces the paper; bad files are refused with file and line."""

import textwrap
from pathlib import Path

import pytest

from app.study.protocol import (
    PROTOCOL_DIR,
    Protocol,
    ProtocolError,
    default_protocol,
    load_protocol,
    parse_protocol,
)
from app.trust.statistics import STATISTIC_NAMES


def test_the_default_file_spells_out_exactly_the_schema_defaults():
    assert default_protocol() == Protocol()
    assert load_protocol(PROTOCOL_DIR / "li-zhang-2024.yaml") == Protocol()


def test_the_default_protocol_has_the_papers_numbers():
    p = default_protocol()
    g = p.game
    assert (g.map_size, g.n_buildings, g.tick_rate, g.time_limit) == (100.0, 6, 10, 300.0)
    assert (g.explosion_time_min, g.explosion_time_max, g.resend_window) == (150.0, 240.0, 15.0)
    t = p.trust
    assert (t.window, t.memory, t.drift, t.risk, t.carry_over) == (10.0, 30.0, 0.02, "mean", True)
    assert set(t.theta_pop) == set(STATISTIC_NAMES)
    a = p.autonomy
    assert (a.autonomy_min, a.autonomy_max, a.pem_threshold) == (0.1, 0.9, -0.01)
    assert (a.initial_windows, a.extension_windows) == (3, 3)
    assert {
        "explanation",
        "seek_confirmation",
        "convey_uncertainty",
        "show_critical_states",
        "apology",
    } <= a.repair.enabled()
    assert p.practice.autonomies == (0.9, 0.1) and p.practice.randomise_robots
    assert (p.practice.min_trials, p.practice.max_trials) == (1, 5)
    assert [c.strategy for c in p.main.conditions] == ["baseline", "trust_preserved"]
    assert [c.label for c in p.main.conditions] == ["Team A", "Team B"]
    assert p.main.trials_per_condition == 6
    assert [i.id for i in p.surveys.fluency] == ["easy", "helpful", "trust", "member", "improve"]
    assert all((i.min, i.max, i.required) == (0, 10, True) for i in p.surveys.fluency)
    assert "accept" in p.surveys.trust.text
    assert not any(
        (
            p.demographics.enabled,
            p.trust_probe.enabled,
            p.nasa_tlx.enabled,
            p.attention_checks.enabled,
        )
    )
    assert p.live.restart_policy == "resume" and p.live.demo_enabled


def test_a_short_protocol_takes_the_defaults_for_the_rest():
    p = parse_protocol("main:\n  trials_per_condition: 2\npractice:\n  max_trials: 1\n")
    assert p.main.trials_per_condition == 2 and p.practice.max_trials == 1
    assert p.trust == Protocol().trust


def refused(text: str) -> ProtocolError:
    with pytest.raises(ProtocolError) as info:
        parse_protocol(textwrap.dedent(text), "bad.yaml")
    return info.value


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("main:\n  trials_per_condition: 0\n", 2, "main.trials_per_condition"),
        ("trust:\n  window: 10\n  risk: median\n", 3, "unknown risk measure"),
        (
            "autonomy:\n  repair:\n    explanation: true\n    bribery: true\n",
            4,
            "unknown setting 'bribery'",
        ),
        ("game:\n  tick_rate: 10\n  fires_min: 5\n  fires_max: 3\n", 1, "fires_min"),
        (
            "main:\n  conditions:\n    - id: a\n      strategy: baseline\n      label: A\n"
            "    - id: b\n      strategy: random\n      label: B\n",
            7,
            "strategy",
        ),
        (
            "main:\n  conditions:\n    - id: a\n      strategy: baseline\n",
            3,
            "missing setting 'label'",
        ),
        ("practice:\n  min_trials: 3\n  max_trials: 2\n", 1, "min_trials"),
        ("trust:\n  theta_pop:\n    trust: 1\n", 2, "missing"),
        ("trust:\n  window: 1\n  window: 2\n", 3, "duplicate key 'window'"),
        ("main:\n  trials_per_condition: [1\n", 3, "not valid YAML"),
        ("- just\n- a list\n", 1, "mapping"),
        ("", 1, "empty"),
        (
            "surveys:\n  fluency:\n    - id: easy\n      text: a\n    - id: easy\n      text: b\n",
            2,
            "unique",
        ),
        ("completion:\n  redirect_url: javascript:alert(1)\n", 2, "http"),
        ("outcomes:\n  withdrawn:\n    redirect_url: ftp://x\n", 3, "http"),
    ],
)
def test_bad_files_are_refused_with_line_and_reason(text, line, words):
    err = refused(text)
    assert err.file == "bad.yaml"
    assert err.line == line, str(err)
    assert words in err.reason
    assert str(err).startswith(f"bad.yaml:{line}: ")


def test_a_missing_file_is_refused_with_its_name(tmp_path: Path):
    with pytest.raises(ProtocolError, match=r"nowhere\.yaml: cannot read"):
        load_protocol(tmp_path / "nowhere.yaml")


def test_a_protocol_is_found_by_name_and_by_path(tmp_path: Path):
    f = tmp_path / "mine.yaml"
    f.write_text("name: mine\n")
    assert load_protocol(f).name == "mine"
    assert load_protocol("li-zhang-2024").name == "li-zhang-2024"


def test_docs_describe_every_setting():
    from app.study.protocol import Protocol as P

    doc = (PROTOCOL_DIR.parent / "docs" / "study.md").read_text()
    skip = {"game", "live"}  # embedded models, documented by their owners and summarised
    for section, field in P.model_fields.items():
        assert f"`{section}`" in doc, section
        model = type(field.get_default(call_default_factory=True))
        if section in skip or not hasattr(model, "model_fields"):
            continue
        for name in model.model_fields:
            assert f"`{name}`" in doc, f"{section}.{name}"


def test_every_protocol_section_has_an_example_in_the_docs_that_loads():
    """Each example in docs/study.md (a ```yaml block or an "Example: `...`") is a protocol the
    loader accepts, and every top-level setting is shown in one, so the examples cannot rot."""
    import re

    import yaml

    from app.study.protocol import Protocol as P

    doc = (PROTOCOL_DIR.parent / "docs" / "study.md").read_text()
    examples = re.findall(r"```yaml\n(.*?)```", doc, re.S)
    examples += re.findall(r"Example[^:`]*:\s*`([^`]+)`", doc, re.S)
    shown: set[str] = set()
    for text in examples:
        parse_protocol(text, "docs/study.md")  # raises ProtocolError naming the problem
        shown |= set(yaml.safe_load(text))
    assert set(P.model_fields) - shown == set()


def test_the_reveal_setting_is_validated():
    from app.study.protocol import ProtocolError, parse_protocol

    p = parse_protocol("autonomy: {reveal: {startup: false}}\n", "quiet.yaml")
    assert p.autonomy.reveal.startup is False
    for text, why in (
        ("autonomy: {reveal: {startup: sometimes}}\n", "startup"),
        ("autonomy: {reveal: {when: later}}\n", "when"),
    ):
        with pytest.raises(ProtocolError, match=why) as err:
            parse_protocol(text, "bad.yaml")
        assert err.value.line == 1


def test_every_problem_of_a_bad_file_is_listed_with_its_line(tmp_path: Path, capsys):
    text = "main:\n  trials_per_condition: 0\npractice:\n  max_trials: x\nbribery: 1\n"
    err = refused(text)
    assert len(err.problems) == 3
    assert err.problems[0] == f"bad.yaml:{err.line}: {err.reason}"
    assert any(p.startswith("bad.yaml:2: main.trials_per_condition") for p in err.problems)
    assert any(p.startswith("bad.yaml:4: practice.max_trials") for p in err.problems)
    assert "bad.yaml:5: bribery: unknown setting 'bribery'" in err.problems
    assert str(err).splitlines() == err.problems
    from app.cli import main

    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert main(["protocol", "check", str(path)]) == 2
    assert capsys.readouterr().err.splitlines() == [
        p.replace("bad.yaml", str(path), 1) for p in err.problems
    ]
    assert main(["protocol", "check", "li-zhang-2024"]) == 0
