"""Shared autonomy (SPEC §4): Baseline SA and Trust-preserved SA with PEM detection and repair."""

from app.autonomy.strategies import (
    EVOLUTIONARY,
    REVOLUTIONARY,
    BaselineSA,
    Decision,
    PEMDetector,
    Strategy,
    TrustPreservedSA,
    WindowRecord,
    clip,
    make_strategy,
)

__all__ = [
    "EVOLUTIONARY",
    "REVOLUTIONARY",
    "BaselineSA",
    "Decision",
    "PEMDetector",
    "Strategy",
    "TrustPreservedSA",
    "WindowRecord",
    "clip",
    "make_strategy",
]
