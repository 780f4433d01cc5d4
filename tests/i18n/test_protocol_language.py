"""The protocol's ``language:``: validated like every setting, picks each per-language text,
and puts the shipped defaults (pages' texts, the robots' sentences) in that language."""

from __future__ import annotations

import pytest

from app.game.engine import Game
from app.game.inputs import Inquire, Instruct
from app.game.scenario import generate_scenario
from app.i18n import translate
from app.study.protocol import Protocol, ProtocolError, default_protocol, parse_protocol


def refused(text: str) -> ProtocolError:
    with pytest.raises(ProtocolError) as info:
        parse_protocol(text, "study.yaml")
    return info.value


def test_the_default_is_english_and_unchanged():
    assert default_protocol().language == "en"
    assert parse_protocol("language: en\n") == Protocol()


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("name: x\nlanguage: xx\n", 2, "language: Value error, no catalog for language 'xx'"),
        ("language: 7\n", 1, "language: Input should be a valid string"),
        (
            "language: de\ntexts:\n  consent: {en: Hello}\n",
            3,
            "texts.consent: Value error, no text for the protocol's language 'de'",
        ),
        (
            "texts:\n  title:\n    en: A\n    fr: B\n",
            2,
            "texts.title: Value error, 'fr' is not a language with a catalog",
        ),
        (
            "language: de\nsurveys:\n  fluency:\n    - id: easy\n      text: {en: Easy}\n",
            5,
            "surveys.fluency.0.text: Value error, no text for the protocol's language 'de'",
        ),
    ],
)
def test_a_bad_language_or_mapping_is_refused_at_its_line(text, line, words):
    err = refused(text)
    assert err.line == line, err
    assert words in err.reason, err.reason
    assert str(err).startswith(f"study.yaml:{line}: ")


def test_a_per_language_mapping_gives_the_protocols_language():
    both = "texts:\n  consent: {en: Please agree., de: Bitte zustimmen.}\n"
    assert parse_protocol(both).texts.consent == "Please agree."
    assert parse_protocol("language: de\n" + both).texts.consent == "Bitte zustimmen."
    # so do optional texts and the robots' sentences
    de = parse_protocol(
        "language: de\nmain:\n  conditions:\n"
        "    - {id: a, strategy: baseline, label: A, debrief: {en: fixed, de: fest}}\n"
        "game:\n  wording:\n    comply: {en: 'On my way.', de: 'Bin unterwegs.'}\n"
    )
    assert de.main.conditions[0].debrief_text == "fest"
    assert de.game.wording.comply == "Bin unterwegs."


def test_the_defaults_are_shown_in_the_protocols_language():
    de = parse_protocol("language: de\n")
    en = Protocol()
    assert de.texts.consent == translate("de", en.texts.consent) != en.texts.consent
    assert de.surveys.fluency[0].text == "Mit diesem Team war es leicht, die Aufgaben zu erledigen."
    assert de.withdrawal.goodbye.startswith("Sie haben Ihre Teilnahme")
    assert de.game.wording.comply == "Alles klar, ich gehe hin."
    # a text of the protocol's own stays as written
    own = parse_protocol("language: de\ntexts:\n  consent: Unsere eigene Einwilligung.\n")
    assert own.texts.consent == "Unsere eigene Einwilligung."
    # values that are data keep their codes: labels and demographic choices, item ids
    assert [c.label for c in de.main.conditions] == ["Team A", "Team B"]
    assert de.demographics.choices[0].choices == en.demographics.choices[0].choices
    assert [i.id for i in de.surveys.fluency] == [i.id for i in en.surveys.fluency]
    assert de.model_dump(exclude={"language"}) != en.model_dump(exclude={"language"})
    assert de.outcomes == en.outcomes and de.main.model_dump() == en.main.model_dump()


def _robot_texts(protocol: Protocol) -> tuple[list[str], list[str]]:
    settings = protocol.game
    game = Game(generate_scenario(7, settings), settings=settings, autonomy={"R1": 0.1, "R2": 0.9})
    game.step([Inquire(robot="R1"), Instruct(robot="R2", building=3)])
    for _ in range(40):
        game.step()
    messages = game.human_view()["messages"]
    return [m["text"] for m in messages], [m["type"] for m in messages]


def test_the_robots_speak_the_protocols_language_with_the_same_event_types():
    en_texts, en_types = _robot_texts(Protocol())
    de_texts, de_types = _robot_texts(parse_protocol("language: de\n"))
    assert de_types == en_types and len(de_texts) >= 4
    assert de_texts[0] == "Status?" and de_texts[1] == "Geh zu Gebäude 3."
    assert all(a != b for a, b in zip(en_texts[1:], de_texts[1:], strict=True)), de_texts
