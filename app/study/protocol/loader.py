"""Loading a protocol file: YAML in, a validated `Protocol` out, or a `ProtocolError` that
names the file, the line and the reason.

The YAML is read with a bounded safe loader, since a protocol may be uploaded by anyone with a
console login and is checked while trials run: at most :data:`MAX_PROTOCOL_BYTES`, nesting at
most :data:`MAX_DEPTH` deep, at most :data:`MAX_ALIASES` aliases and :data:`MAX_VALUES` values
once aliases are expanded (a "billion laughs" file of nested aliases is refused at its line
before anything walks it), and only YAML's plain types: any explicit tag other than the core
schema's (``!!python/...``, ``!!binary``, ``!!set``, an unknown ``!tag``) is refused at its line.
Every refusal is a `ProtocolError` ``file:line: reason``, never another exception.
"""

from __future__ import annotations

import copy
import functools
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from app.shipped import shipped_dir
from app.study.protocol.model import DEFAULT_PROTOCOL_NAME, Protocol

PROTOCOL_DIR = shipped_dir("study_protocols")

#: a protocol file's largest size (the console's upload limit too)
MAX_PROTOCOL_BYTES = 256_000
#: deepest nesting of mappings and lists (the shipped protocols need 5)
MAX_DEPTH = 40
#: aliases (``*name``) in one file
MAX_ALIASES = 200
#: values (scalars, mappings and lists) once every alias is expanded: a 256 kB file of plain
#: values has about 60,000
MAX_VALUES = 200_000
_CORE = "tag:yaml.org,2002:"
#: the tags a protocol may hold: YAML's core schema (and the merge key ``<<``)
ALLOWED_TAGS = frozenset(
    _CORE + t for t in ("str", "int", "float", "bool", "null", "seq", "map", "timestamp", "merge")
)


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
        self.more = tuple(more)
        self.problems = [_where(file, ln, why) for ln, why in [(line, reason), *self.more]]
        super().__init__("\n".join(self.problems))

    def __reduce__(self) -> tuple[Any, ...]:  # pickled from the checking process
        return (type(self), (self.file, self.line, self.reason, self.more))


def _where(file: str, line: int | None, reason: str) -> str:
    return f"{file}:{line}: {reason}" if line is not None else f"{file}: {reason}"


class _BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader, counting aliases and nesting depth as it composes (its parser and
    scanner are not recursive; its composer is, one call per level)."""

    def __init__(self, text: str, file: str) -> None:
        super().__init__(text)
        self.file = file
        self.depth = 0
        self.aliases = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()
        line = event.start_mark.line + 1
        if isinstance(event, yaml.AliasEvent):
            self.aliases += 1
            if self.aliases > MAX_ALIASES:
                raise ProtocolError(self.file, line, f"more than {MAX_ALIASES} aliases (*name)")
        if self.depth >= MAX_DEPTH:
            raise ProtocolError(self.file, line, f"nested more than {MAX_DEPTH} levels deep")
        self.depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


def _line(node: yaml.Node) -> int:
    return int(node.start_mark.line) + 1


def _check_nodes(root: yaml.Node, file: str) -> None:
    """Tags, duplicate keys and the expanded size, each node once however often it is aliased
    (a walk of the graph, not of the tree it stands for)."""
    size: dict[int, int] = {}  # id(node) -> values under it, itself included, aliases expanded
    open_: set[int] = set()  # nodes whose children are being walked
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        if id(node) in size:
            continue
        if not children_done and id(node) in open_:
            raise ProtocolError(file, _line(node), "an alias refers to a value that contains it")
        if node.tag not in ALLOWED_TAGS:
            raise ProtocolError(
                file, _line(node), f"tag {node.tag.replace(_CORE, '!!')!r} is not allowed"
            )
        if isinstance(node, yaml.ScalarNode):
            size[id(node)] = 1
            continue
        if isinstance(node, yaml.MappingNode):
            children = [n for pair in node.value for n in pair]
        else:
            children = list(node.value)
        if not children_done:
            if isinstance(node, yaml.MappingNode):
                seen: set[Any] = set()
                for key, _ in node.value:
                    if isinstance(key, yaml.ScalarNode) and key.tag != _CORE + "merge":
                        if key.value in seen:
                            raise ProtocolError(file, _line(key), f"duplicate key {key.value!r}")
                        seen.add(key.value)
            open_.add(id(node))
            stack.append((node, True))
            stack.extend((child, False) for child in children if id(child) not in size)
            continue
        open_.discard(id(node))
        total = 1 + sum(size[id(child)] for child in children)
        if total > MAX_VALUES:
            raise ProtocolError(
                file,
                _line(node),
                f"more than {MAX_VALUES} values once its aliases are expanded",
            )
        size[id(node)] = total


#: a run of flow openers deeper than the limit, refused before the scanner (which looks up to
#: 1024 characters ahead for a simple key at every level: about a second on such a run)
_DEEP_RUN = re.compile(r"[\[{](?:\s*[\[{]){" + str(MAX_DEPTH) + "}")


def _load_yaml(text: str, file: str) -> tuple[yaml.Node, Any]:
    """The composed root node and the constructed data of protocol ``text``: the data a copy of
    their own (the same file is read several times as a server starts, and PyYAML's pure-Python
    composer takes about a tenth of a second on a shipped protocol; a refused text is read again)."""
    root, data = _loaded_yaml(text, file)
    return root, copy.deepcopy(data)


@functools.lru_cache(maxsize=8)
def _loaded_yaml(text: str, file: str) -> tuple[yaml.Node, Any]:
    """:func:`_load_yaml`'s work, for the last few texts read; its data are not to be changed."""
    if len(text) > MAX_PROTOCOL_BYTES or len(text.encode("utf-8")) > MAX_PROTOCOL_BYTES:
        raise ProtocolError(file, 1, f"larger than {MAX_PROTOCOL_BYTES // 1000} kB")
    deep = _DEEP_RUN.search(text)
    if deep is not None:
        line = text.count("\n", 0, deep.start()) + 1
        raise ProtocolError(file, line, f"nested more than {MAX_DEPTH} levels deep")
    try:
        loader = _BoundedLoader(text, file)
    except yaml.reader.ReaderError as exc:  # a character YAML does not allow
        line = text.count("\n", 0, max(0, exc.position)) + 1
        raise ProtocolError(file, line, f"not valid YAML: {exc.reason}") from None
    try:
        try:
            root = loader.get_single_node()
        except yaml.MarkedYAMLError as exc:
            mark = exc.problem_mark or exc.context_mark
            line = mark.line + 1 if mark is not None else 1
            raise ProtocolError(file, line, f"not valid YAML: {exc.problem or exc}") from None
        except yaml.reader.ReaderError as exc:
            line = text.count("\n", 0, max(0, exc.position)) + 1
            raise ProtocolError(file, line, f"not valid YAML: {exc.reason}") from None
        except yaml.YAMLError as exc:
            raise ProtocolError(file, 1, f"not valid YAML: {exc}") from None
        if root is None:
            raise ProtocolError(file, 1, "the file is empty")
        _check_nodes(root, file)
        try:
            data = loader.construct_document(root)
        except yaml.MarkedYAMLError as exc:
            mark = exc.problem_mark or exc.context_mark
            line = mark.line + 1 if mark is not None else _line(root)
            raise ProtocolError(file, line, f"not valid YAML: {exc.problem or exc}") from None
        except (yaml.YAMLError, ValueError, TypeError, OverflowError) as exc:
            raise ProtocolError(file, _line(root), f"not valid YAML: {exc}") from None
        return root, data
    finally:
        loader.dispose()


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


def _part(part: int | str) -> str:
    """One step of a setting's path, quoted unless a plain name or index."""
    text = str(part)
    return text if isinstance(part, int) or re.fullmatch(r"[\w-]+", text) else repr(text)


def _problem(root: yaml.Node | None, err: Any) -> tuple[int | None, str]:
    """(line, reason) of one Pydantic error."""
    loc = tuple(err["loc"])
    path = ".".join(_part(p) for p in loc)
    message = err["msg"]
    if err["type"] == "extra_forbidden":
        message = f"unknown setting {loc[-1]!r}"
    elif err["type"] == "missing":
        message = f"missing setting {loc[-1]!r}"
    return _line_of(root, loc), f"{path}: {message}" if path else message


def parse_protocol(text: str, file: str = "<protocol>") -> Protocol:
    """Validate protocol `text` (YAML); a bad one raises ProtocolError with file and line."""
    root, data = _load_yaml(text, file)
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
    "MAX_PROTOCOL_BYTES",
    "PROTOCOL_DIR",
    "ProtocolError",
    "default_protocol",
    "load_protocol",
    "parse_protocol",
    "protocol_path",
]
