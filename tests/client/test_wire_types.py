"""types/wire.d.ts is what scripts/js_types.py writes from the server's models now (a change to
a message, an input, the view's schema or the page's server values needs the file written
again: ``.venv/bin/python scripts/js_types.py``), and the types it writes say what the models do."""

from __future__ import annotations

import importlib.util
import re
from types import ModuleType

import pytest

from tests.client.conftest import ROOT


def _script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("js_types", ROOT / "scripts" / "js_types.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def written() -> str:
    return _script().render()


def test_the_committed_types_are_not_stale(written):
    committed = (ROOT / "types" / "wire.d.ts").read_text()
    assert committed == written, (
        "types/wire.d.ts is stale: run .venv/bin/python scripts/js_types.py"
    )


def _block(text: str, name: str) -> str:
    match = re.search(rf"export type {name} = (\{{.*?\n\}}|[^\n]*);", text, re.S)
    assert match, name
    return match.group(1)


def test_the_types_say_what_the_models_do(written):
    from app.game.inputs import HUMAN_INPUTS, PARTICIPANT_KINDS

    # what the server writes has every field; what it reads may lack a defaulted one
    assert "  last_seq: number;" in _block(written, "StateMessage")
    assert "  reason: string | null;" in _block(written, "AckMessage")
    assert "  v?: 1;" in _block(written, "InputMessage")
    # every participant input, by its kind
    union = _block(written, "ParticipantInput")
    assert set(union.split(" | ")) == {cls.__name__ for cls in HUMAN_INPUTS}
    assert f"  input: {union};" in _block(written, "InputMessage")  # its schema, not a dict's
    kinds = set(re.findall(r'kind: "(\w+)";', written))  # required: the union's tag
    assert kinds == set(PARTICIPANT_KINDS)
    assert '  target: number | "shelter";' in _block(written, "Move")
    # the view: its "schema" key (an alias), and an optional part is nullable
    view = _block(written, "HumanView")
    assert "  schema: number;" in view and "  gas: GasView | null;" in view
    assert 'state: "uninjured" | "injured" | "treated" | "delivered";' in _block(
        written, "VictimView"
    )


def test_the_check_mode_reports_a_stale_file(tmp_path, monkeypatch, capsys):
    script = _script()
    monkeypatch.setattr(script, "OUT", tmp_path / "wire.d.ts")
    monkeypatch.setattr(script, "ROOT", tmp_path)
    (tmp_path / "wire.d.ts").write_text("// old\n")
    assert script.main(["--check"]) == 1
    assert "stale" in capsys.readouterr().out
    assert script.main([]) == 0
    assert script.main(["--check"]) == 0
