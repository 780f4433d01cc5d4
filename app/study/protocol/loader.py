"""Loading a protocol file: YAML in, a validated `Protocol` out, or a `ProtocolError` that
names the file, the line and the reason."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from app.study.protocol.model import DEFAULT_PROTOCOL_NAME, Protocol

PROTOCOL_DIR = Path(__file__).resolve().parents[3] / "study_protocols"


class ProtocolError(ValueError):
    """A protocol file that cannot be used: `file`, 1-based `line` (or None) and `reason` of
    its first problem; `problems` lists every one as ``file:line: reason`` (the first too).

    ``str()`` is the first problem, followed by one line per further problem."""

    def __init__(
        self,
        file: str,
        line: int | None,
        reason: str,
        more: Sequence[tuple[int | None, str]] = (),
    ) -> None:
        self.file, self.line, self.reason = file, line, reason
        self.problems = [_where(file, ln, why) for ln, why in [(line, reason), *more]]
        super().__init__("\n".join(self.problems))


def _where(file: str, line: int | None, reason: str) -> str:
    return f"{file}:{line}: {reason}" if line is not None else f"{file}: {reason}"


def _check_duplicates(node: yaml.Node, file: str) -> None:
    if isinstance(node, yaml.MappingNode):
        seen: set[Any] = set()
        for key, value in node.value:
            if isinstance(key, yaml.ScalarNode):
                if key.value in seen:
                    raise ProtocolError(
                        file, key.start_mark.line + 1, f"duplicate key {key.value!r}"
                    )
                seen.add(key.value)
            _check_duplicates(value, file)
    elif isinstance(node, yaml.SequenceNode):
        for item in node.value:
            _check_duplicates(item, file)


def _line_of(root: yaml.Node | None, loc: tuple[int | str, ...]) -> int | None:
    """The line of the YAML node at Pydantic error location `loc` (or of its nearest parent)."""
    if root is None:
        return None
    node: yaml.Node = root
    line = node.start_mark.line + 1
    for part in loc:
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                if isinstance(key, yaml.ScalarNode) and key.value == str(part):
                    line = key.start_mark.line + 1
                    node = value
                    break
            else:
                continue  # a union/validator tag in loc, or a missing key: stay at the parent
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int):
            if 0 <= part < len(node.value):
                node = node.value[part]
                line = node.start_mark.line + 1
            else:
                break
        else:
            continue
    return line


def _problem(root: yaml.Node | None, err: Any) -> tuple[int | None, str]:
    """(line, reason) of one Pydantic error."""
    loc = tuple(err["loc"])
    path = ".".join(str(p) for p in loc)
    message = err["msg"]
    if err["type"] == "extra_forbidden":
        message = f"unknown setting {loc[-1]!r}"
    elif err["type"] == "missing":
        message = f"missing setting {loc[-1]!r}"
    return _line_of(root, loc), f"{path}: {message}" if path else message


def parse_protocol(text: str, file: str = "<protocol>") -> Protocol:
    """Validate protocol `text` (YAML); a bad one raises ProtocolError with file and line."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        raise ProtocolError(file, line, f"not valid YAML: {exc.problem or exc}") from None
    except yaml.YAMLError as exc:
        raise ProtocolError(file, None, f"not valid YAML: {exc}") from None
    if root is None:
        raise ProtocolError(file, 1, "the file is empty")
    _check_duplicates(root, file)
    data = yaml.safe_load(text)
    if not isinstance(data, dict):
        raise ProtocolError(file, root.start_mark.line + 1, "a protocol is a mapping of sections")
    try:
        return Protocol.model_validate(data)
    except ValidationError as exc:
        found = [_problem(root, err) for err in exc.errors(include_url=False)]
        (line, reason), rest = found[0], found[1:]
        raise ProtocolError(file, line, reason, rest) from None


def protocol_path(path: str | Path | None = None) -> Path:
    """The file `load_protocol(path)` reads: a bare name is looked up in `study_protocols/`;
    None is the default protocol's."""
    if path is None:
        path = DEFAULT_PROTOCOL_NAME
    p = Path(path)
    if not p.exists() and p.suffix == "" and (PROTOCOL_DIR / f"{p}.yaml").exists():
        p = PROTOCOL_DIR / f"{p}.yaml"
    return p


def load_protocol(path: str | Path | None = None) -> Protocol:
    """Load and validate a protocol file; a bare name is looked up in `study_protocols/`.

    Without a path, the default protocol (the paper's study) is loaded.
    """
    if path is None:
        path = DEFAULT_PROTOCOL_NAME
    p = protocol_path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ProtocolError(
            str(path), None, f"cannot read the file: {exc.strerror or exc}"
        ) from None
    except UnicodeDecodeError:
        raise ProtocolError(str(path), None, "the file is not UTF-8 text") from None
    return parse_protocol(text, str(p))


def default_protocol() -> Protocol:
    return load_protocol(None)


__all__ = [
    "PROTOCOL_DIR",
    "ProtocolError",
    "default_protocol",
    "load_protocol",
    "parse_protocol",
    "protocol_path",
]
