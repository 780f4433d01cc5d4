"""The browser client's tools: node, and the pinned typescript of package-lock.json in
node_modules (``bash scripts/setup.sh --with-client``, which ``scripts/test.sh`` runs)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TSC = ROOT / "node_modules" / ".bin" / "tsc"


@pytest.fixture(scope="session")
def node() -> str:
    found = shutil.which("node")
    if found is None:
        pytest.skip("node is not installed (bash scripts/setup.sh --with-client)")
    return found


@pytest.fixture(scope="session")
def tsc(node: str) -> Path:
    if not TSC.exists():
        pytest.skip("node_modules lacks typescript (bash scripts/setup.sh --with-client)")
    return TSC
