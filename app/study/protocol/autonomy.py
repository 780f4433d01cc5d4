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


class RevealSettings(_Model):
    """What a repair may tell the participant of the hidden gas leak, and when.

    Show critical states (the gas on the map) and seek confirmation (a reply naming the gas
    building and its density) reveal the leak. The start-up revolutionary period (the first
    `initial_windows` of a robot's first trial in the condition) is the paper's ("at the
    beginning of the teaming process"); whether its repairs may reveal the gas the paper does
    not say. true (the default, SPEC §4's reading): every enabled repair in every
    revolutionary window, so show critical states puts the gas on the map from the first tick
    of the condition; false: the start-up windows deploy the other enabled repairs only, and
    the revealing ones come only after a detected drop in trust (an inflection)."""

    startup: bool = Field(
        True, description="repairs of the start-up windows may reveal the hidden gas leak"
    )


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
    reveal: RevealSettings = RevealSettings()

    @model_validator(mode="after")
    def _order(self) -> AutonomySettings:
        if self.autonomy_min > self.autonomy_max:
            raise ValueError(
                f"autonomy_min ({self.autonomy_min}) exceeds autonomy_max ({self.autonomy_max})"
            )
        return self


__all__ = ["REPAIR_NAMES", "AutonomySettings", "RepairSettings", "RevealSettings"]
