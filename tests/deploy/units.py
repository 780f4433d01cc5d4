"""Run the commands of systemd unit files without systemd: what the units in ``deploy/systemd``
(and Debian's ``caddy.service`` with its drop-in) would start, with this machine's paths put in
for the installed ones (``/opt/sartrust/venv`` -> the checkout's ``.venv`` and so on)."""

from __future__ import annotations

import shlex
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Unit:
    """The ``[Service]`` settings of a unit (and its drop-ins) that starting it needs."""

    exec_start_pre: list[list[str]] = field(default_factory=list)
    exec_start: list[str] = field(default_factory=list)
    exec_start_post: list[list[str]] = field(default_factory=list)
    environment: dict[str, str] = field(default_factory=dict)
    working_directory: str | None = None
    type: str = "simple"


def _lines(path: Path) -> list[tuple[str, str, str]]:
    """(section, key, value) of every setting, in order."""
    out, section = [], ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1]
            continue
        key, _, value = line.partition("=")
        out.append((section, key.strip(), value.strip()))
    return out


def read_env_file(path: Path) -> dict[str, str]:
    env = {}
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if line and not line.startswith("#"):
            key, _, value = line.partition("=")
            env[key.strip()] = value.strip().strip('"')
    return env


def load(paths: list[Path], *, instance: str = "", mapping: dict[str, str] | None = None) -> Unit:
    """The unit of ``paths`` (the unit file, then its drop-ins), ``%i`` = ``instance``, each
    path in ``mapping`` replaced by its value (longest first)."""
    mapping = mapping or {}

    def subst(text: str) -> str:
        text = text.replace("%i", instance).replace("%%", "\0")
        for old in sorted(mapping, key=len, reverse=True):
            text = text.replace(old, mapping[old])
        return text.replace("\0", "%")

    unit = Unit()
    for path in paths:
        for section, key, value in _lines(path):
            if section != "Service":
                continue
            value = subst(value)
            if key == "ExecStart":
                unit.exec_start = shlex.split(value)
            elif key == "ExecStartPre":
                unit.exec_start_pre.append(shlex.split(value))
            elif key == "ExecStartPost":
                unit.exec_start_post.append(shlex.split(value))
            elif key == "Environment":
                for item in shlex.split(value):
                    k, _, v = item.partition("=")
                    unit.environment[k] = v
            elif key == "EnvironmentFile":
                unit.environment.update(read_env_file(Path(value.lstrip("-"))))
            elif key == "WorkingDirectory":
                unit.working_directory = value
            elif key == "Type":
                unit.type = value
    if not unit.exec_start:
        raise ValueError(f"{paths[0]}: no ExecStart")
    return unit


__all__ = ["Unit", "load", "read_env_file"]
