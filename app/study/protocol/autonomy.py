"""SPEC §4 settings: shared autonomy and trust repair."""

from __future__ import annotations

from pydantic import Field, model_validator

from app.autonomy.strategies import DEFAULTS
from app.game.inputs import REPAIR_STRATEGIES
from app.study.protocol.base import _Model

#: The repair strategies the engine knows (SPEC §4); the protocol switches each on or off.
REPAIR_NAMES = REPAIR_STRATEGIES


class RepairSettings(_Model):
    """Which trust-repair strategies (the paper's Table I) a robot deploys in a revolutionary
    period. Where two apply to the same reply the engine prefers seek confirmation over
    explanation (on a refusal) and apology over denial (after a mistake)."""

    explanation: bool = True
    seek_confirmation: bool = True
    convey_uncertainty: bool = True
    show_critical_states: bool = True
    apology: bool = True
    denial: bool = False

    def enabled(self) -> frozenset[str]:
        return frozenset(name for name in REPAIR_NAMES if getattr(self, name))


class AutonomySettings(_Model):
    autonomy_min: float = Field(
        DEFAULTS.autonomy_min, ge=0, le=1, description="clip: lowest autonomy"
    )
    autonomy_max: float = Field(
        DEFAULTS.autonomy_max, ge=0, le=1, description="clip: highest autonomy"
    )
    pem_threshold: float = Field(
        DEFAULTS.pem_threshold,
        lt=0,
        description="a window with D_k below this (per second) is an inflection",
    )
    initial_windows: int = Field(
        DEFAULTS.initial_windows,
        ge=0,
        description="revolutionary windows at the start of a robot's first trial",
    )
    extension_windows: int = Field(
        DEFAULTS.extension_windows,
        ge=0,
        description="revolutionary windows after the last inflection",
    )
    repair: RepairSettings = RepairSettings()

    @model_validator(mode="after")
    def _order(self) -> AutonomySettings:
        if self.autonomy_min > self.autonomy_max:
            raise ValueError(
                f"autonomy_min ({self.autonomy_min}) exceeds autonomy_max ({self.autonomy_max})"
            )
        return self


__all__ = ["REPAIR_NAMES", "AutonomySettings", "RepairSettings"]
