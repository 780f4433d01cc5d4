"""Every participant-facing text is in every catalog, and no participant template holds text
outside ``{% trans %}`` / ``_()``.

The message ids are extracted from the source as ``scripts/i18n.sh extract`` does (Babel with
``babel.cfg``: the Python markers, the templates' i18n calls, the game's JavaScript), so a
text added anywhere without its translation fails here, as does a translation that drops or
renames a placeholder."""

from __future__ import annotations

import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest
from babel.messages.pofile import read_po
from jinja2 import nodes

from app.i18n import LANGUAGES, SOURCE_LANGUAGE, po_path, translate, translations
from app.web.templating import TEMPLATES_DIR, templates

REPO = Path(__file__).resolve().parents[2]
OTHER_LANGUAGES = [lang for lang in LANGUAGES if lang != SOURCE_LANGUAGE]


@pytest.fixture(scope="module")
def extracted(tmp_path_factory):
    """The message ids of the source as they are now (a fresh ``pybabel extract``)."""
    pot = tmp_path_factory.mktemp("pot") / "messages.pot"
    script = (REPO / "scripts" / "i18n.sh").read_text()
    keywords = re.findall(r"-k (\S+)", script)
    assert "N_" in keywords and "Message" in keywords, keywords
    args = ["extract", "-F", "babel.cfg", "-o", str(pot), *(f"-k{k}" for k in keywords), "."]
    subprocess.run(
        [sys.executable, "-m", "babel.messages.frontend", *args],
        cwd=REPO, check=True, capture_output=True, timeout=300,
    )  # fmt: skip
    with pot.open("rb") as f:
        catalog = read_po(f)
    return {m.id: m for m in catalog if m.id}


def test_the_source_has_the_participant_texts(extracted):
    ids = {i if isinstance(i, str) else i[0] for i in extracted}
    # one of each kind: a protocol default, a robot sentence, an error page, a template block
    for text in (
        "I have read the above and agree to take part.",
        "Sure, I am going there.",
        "Page not found",
        "Step %(n)s of %(m)s",
    ):
        assert text in ids
    assert len(ids) > 150


def test_there_is_a_second_language():
    assert SOURCE_LANGUAGE == "en" and "de" in OTHER_LANGUAGES


_PLACEHOLDER = re.compile(r"\{(\w+)\}|%\((\w+)\)s")


def _placeholders(text: str) -> list[str]:
    return sorted(a or b for a, b in _PLACEHOLDER.findall(text))


@pytest.mark.parametrize("language", OTHER_LANGUAGES)
def test_every_text_is_translated_with_its_placeholders(extracted, language):
    with po_path(language).open("rb") as f:
        catalog = read_po(f, locale=language)
    problems = []
    for msgid in extracted:
        found = catalog.get(msgid)
        if (
            found is None
            or not found.string
            or (not isinstance(found.string, str) and not all(found.string))
        ):
            problems.append(f"untranslated: {msgid!r}")
            continue
        if found.fuzzy:
            problems.append(f"fuzzy (not checked by a translator yet): {msgid!r}")
        ids = [msgid] if isinstance(msgid, str) else list(msgid)
        strings = [found.string] if isinstance(found.string, str) else list(found.string)
        want = _placeholders(ids[-1])
        for s in strings:
            if _placeholders(s) != want:
                problems.append(f"placeholders of {msgid!r}: {_placeholders(s)} != {want}")
        if "<" in ids[0] and re.findall(r"</?\w+", ids[0]) != re.findall(r"</?\w+", strings[0]):
            problems.append(f"markup of {msgid!r} differs")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("language", OTHER_LANGUAGES)
def test_the_catalog_compiles_and_translates(language):
    t = translations(language)
    assert translate(language, "Page not found") != "Page not found"
    assert t.ngettext("You have played %(count)s practice game.",
                      "You have played %(count)s practice games.", 2) != (
        "You have played %(count)s practice games.")  # fmt: skip
    # a text of the protocol's own is not a message id: it is shown as written
    assert translate(language, "Eine eigene Einwilligung.") == "Eine eigene Einwilligung."


# ---- no literal text in the participant templates ----

#: words that are the same in every language: names, key caps
NEUTRAL = {"SARTrust", "Shift", "R1", "R2"}
#: attributes whose value a participant reads or hears
SPOKEN = {"aria-label", "title", "alt", "placeholder", "aria-description", "aria-roledescription"}


class _Text(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.found: list[str] = []

    def handle_data(self, data: str) -> None:
        self.found.append(data)

    def handle_starttag(self, tag, attrs) -> None:
        self.found.extend(v for k, v in attrs if k in SPOKEN and v)


def _words(text: str) -> list[str]:
    out = []
    for word in re.findall(r"[^\W\d_][\w'’-]*", text.replace("\x00", " ")):
        if word in NEUTRAL or len(word) == 1:
            continue
        out.append(word)
    return out


def literal_text(source: str) -> list[str]:
    """The words of a template outside its i18n calls: template data, with every expression,
    statement and ``{% trans %}`` block replaced by a gap."""
    tree = templates.env.parse(source)
    for block in tree.find_all(nodes.Block):
        if block.name.endswith("_class"):  # an attribute value of the base (CSS classes)
            block.body = []
    pieces = []
    for output in tree.find_all(nodes.Output):
        for node in output.nodes:
            pieces.append(node.data if isinstance(node, nodes.TemplateData) else "\x00")
        pieces.append("\x00")
    parser = _Text()
    parser.feed("".join(pieces))
    parser.close()
    return [w for text in parser.found for w in _words(text)]


def participant_templates() -> list[Path]:
    return sorted(p for p in TEMPLATES_DIR.rglob("*.html") if "console" not in p.parts)


def test_the_check_finds_literal_text():
    assert literal_text("<p>Hello {{ name }}</p>") == ["Hello"]
    assert literal_text('<button aria-label="Close">{% trans %}Close{% endtrans %}</button>') == [
        "Close"
    ]
    assert literal_text("<p>{% trans %}Hello{% endtrans %} <kbd>Q</kbd> R1 · SARTrust</p>") == []
    assert literal_text("<p>{{ _('Hello') }}</p>{# a comment #}") == []


@pytest.mark.parametrize(
    "path", participant_templates(), ids=lambda p: str(p.relative_to(TEMPLATES_DIR))
)
def test_participant_templates_have_no_untranslated_text(path):
    assert literal_text(path.read_text(encoding="utf-8")) == []


@pytest.mark.parametrize("language", OTHER_LANGUAGES)
def test_the_game_page_gets_every_text_its_script_and_the_engine_show(extracted, language):
    from app.i18n import CLIENT_SOURCES, client_catalog

    sent = client_catalog(language)
    wanted = {
        msgid
        for msgid, m in extracted.items()
        if isinstance(msgid, str) and any(str(p).startswith(CLIENT_SOURCES) for p, _ in m.locations)
    }
    assert len(wanted) > 100
    assert wanted <= set(sent), sorted(wanted - set(sent))
    assert sent["Building {building} has already been searched."] == translate(
        language, "Building {building} has already been searched."
    )
    assert "Step %(n)s of %(m)s" not in sent  # the study pages' texts stay on the server
    assert client_catalog(SOURCE_LANGUAGE) == {}


# ---- no literal text handed to a participant page from the web layer ----

#: the calls that put a text on a participant's page, and which of their arguments are words
#: (positions after the request/status arguments, and keywords)
PAGE_CALLS = {
    "message": ({1, 2}, {"title", "text"}),
    "message_page": ({2, 3}, {"title", "message"}),
    "outcome_page": (set(), {"title", "text"}),
    "Action": ({0}, {"label"}),
    "HTTPException": ({1}, {"detail"}),
}


def _literal_words(node) -> bool:
    """A string written out in the call (a literal or an f-string), not marked for the catalog."""
    import ast

    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return bool(re.search(r"[A-Za-z]{2}", node.value))
    return isinstance(node, ast.JoinedStr)


def unmarked_texts(source: str) -> list[int]:
    """The lines of `source` that hand a participant page a text not marked N_()/Message()."""
    import ast

    tree = ast.parse(source)
    api = set()  # the calls inside an /api route answer JSON, in English
    for fn in ast.walk(tree):
        if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef) and any(
            isinstance(d, ast.Call) and d.args and isinstance(d.args[0], ast.Constant)
            and str(d.args[0].value).startswith("/api")
            for d in fn.decorator_list
        ):  # fmt: skip
            api.update(id(n) for n in ast.walk(fn))
    lines = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call) or id(node) in api:
            continue
        name = (
            node.func.attr
            if isinstance(node.func, ast.Attribute)
            else getattr(node.func, "id", None)
        )
        if name not in PAGE_CALLS:
            continue
        positions, keywords = PAGE_CALLS[name]
        args = [a for i, a in enumerate(node.args) if i in positions]
        args += [k.value for k in node.keywords if k.arg in keywords]
        lines += [a.lineno for a in args if _literal_words(a)]
    return lines


def test_the_check_finds_unmarked_page_texts():
    assert unmarked_texts('message(request, "Oops", N_("Fine."), status=400)') == [1]
    assert unmarked_texts('message_page(request, 404, N_("A"), f"B {x}")') == [1]
    assert unmarked_texts('message(request, N_("A"), Message("B {x}", x=1), status=400)') == []
    assert unmarked_texts('HTTPException(404, "no such participant")') == [1]


#: the web layer's modules that serve researchers (the console, its login) or machines (the
#: JSON API, metrics): English only
NOT_PARTICIPANT_FACING = {"auth.py", "login.py", "api.py", "prometheus.py", "docs.py", "check.py"}


def web_modules() -> list[Path]:
    web = REPO / "app" / "web"
    return sorted(
        p for p in web.rglob("*.py")
        if not p.name.startswith("console") and p.name not in NOT_PARTICIPANT_FACING
    )  # fmt: skip


@pytest.mark.parametrize("path", web_modules(), ids=lambda p: p.name)
def test_participant_pages_get_only_catalog_texts(path):
    assert unmarked_texts(path.read_text(encoding="utf-8")) == [], path


def unmarked_refusals(source: str) -> list[int]:
    """The lines of `source` whose refusal of a participant's request says a text not marked
    N_()/Message(): ``raise FlowError("...")`` (and its kin), ``AnswerError({...: "..."})``,
    ``errors[name] = "..."``."""
    import ast

    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call):
            name = getattr(node.func, "id", getattr(node.func, "attr", None))
            if name in ("FlowError", "UnknownParticipant") and node.args:
                lines += [node.lineno] if _literal_words(node.args[0]) else []
            if name == "AnswerError" and node.args and isinstance(node.args[0], ast.Dict):
                lines += [v.lineno for v in node.args[0].values if _literal_words(v)]
        elif isinstance(node, ast.Assign) and _literal_words(node.value):
            target = node.targets[0]
            if isinstance(target, ast.Subscript) and getattr(target.value, "id", None) == "errors":
                lines.append(node.lineno)
    return lines


def test_the_check_finds_unmarked_refusals():
    assert unmarked_refusals('raise FlowError("nope")\nraise FlowError(N_("fine"))') == [1]
    assert unmarked_refusals('raise AnswerError({"a": f"x {y}", "b": N_("ok")})') == [1]
    assert unmarked_refusals('errors[item.id] = "required"\nerrors[k] = REQUIRED') == [1]


@pytest.mark.parametrize(
    "path", sorted((REPO / "app" / "study").glob("*.py")), ids=lambda p: p.name
)
def test_refusals_a_participant_reads_are_catalog_texts(path):
    source = path.read_text(encoding="utf-8")
    found = [
        n for n in unmarked_refusals(source) if "pragma: no cover" not in source.splitlines()[n - 1]
    ]
    assert found == [], path


# ---- no literal text a participant's page can meet on the trial's socket ----

#: the error codes only a program that does not follow the protocol meets (the browser client
#: never sends such a message): their texts stay English, for whoever wrote that program
PROGRAM_ERRORS = {
    "MALFORMED",
    "BAD_VERSION",
    "UNKNOWN_TYPE",
    "BAD_INPUT",
    "FORBIDDEN_INPUT",
    "TOO_LARGE",
}


def unmarked_socket_texts(source: str) -> list[int]:
    """The lines of `source` that put a text not marked N_()/Message() into a message the
    server sends a participant's page: an ``ErrorMessage``'s ``message``, an ``AckMessage``'s
    ``reason``, a ``ProtocolError``'s text (but for :data:`PROGRAM_ERRORS`), written in the call
    or in a name assigned in the same function."""
    import ast

    tree = ast.parse(source)
    lines = []
    for fn in [
        tree,
        *(n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)),
    ]:
        texts = []
        for node in ast.walk(fn):
            if not isinstance(node, ast.Call):
                continue
            name = getattr(node.func, "attr", getattr(node.func, "id", None))
            if name == "ProtocolError" and len(node.args) >= 2:
                code = node.args[0]
                code_name = getattr(code, "attr", getattr(code, "id", None))
                if code_name not in PROGRAM_ERRORS:
                    texts.append(node.args[1])
            elif name in ("ErrorMessage", "AckMessage"):
                texts += [k.value for k in node.keywords if k.arg in ("message", "reason")]
        names = {t.id for t in texts if isinstance(t, ast.Name)}
        lines += [t.lineno for t in texts if _literal_words(t)]
        for node in ast.walk(fn):
            if (
                isinstance(node, ast.Assign)
                and _literal_words(node.value)
                and any(isinstance(t, ast.Name) and t.id in names for t in node.targets)
            ):
                lines.append(node.lineno)
    return sorted(set(lines))


def test_the_check_finds_unmarked_socket_texts():
    assert unmarked_socket_texts('ErrorMessage(code=X, message="busy")') == [1]
    assert unmarked_socket_texts('ErrorMessage(code=X, message=N_("busy"))') == []
    assert unmarked_socket_texts(
        'def f():\n    m = f"at most {n}"\n    ErrorMessage(code=X, message=m)'
    ) == [2]
    assert unmarked_socket_texts('AckMessage(seq=1, reason=f"not applied ({e})")') == [1]
    assert unmarked_socket_texts('ProtocolError(p.OUT_OF_PLACE, f"the trial is {s}", seq)') == [1]
    assert unmarked_socket_texts('ProtocolError(p.MALFORMED, f"not JSON: {exc}")') == []
    assert unmarked_socket_texts('ProtocolError(p.RATE_LIMITED, Message("{n} waiting", n=1))') == []


def socket_modules() -> list[Path]:
    return sorted(
        [*(REPO / "app" / "live").rglob("*.py"), REPO / "app" / "web" / "routes" / "ws.py"]
    )


@pytest.mark.parametrize("path", socket_modules(), ids=lambda p: str(p.relative_to(REPO)))
def test_what_the_socket_tells_a_participant_is_a_catalog_text(path):
    assert unmarked_socket_texts(path.read_text(encoding="utf-8")) == [], path
