"""The trust models by name, and which one the validity table recommends.

``li-zhang-2024`` is the paper's relational event model and filter (docs/model.md §1–9), the
default wherever the paper is reproduced: the default protocol, and ``sartrust fit`` /
``infer`` / ``validate`` without ``--model``. ``trust-dynamics`` is trust moved by what the
participant sees (docs/model.md §10). ``recommended`` is not a fixed name: it is whichever of
the two a pilot's held-out reports support (app.trust.selection.choose_model), chosen where the
pilot is — ``sartrust fit --model recommended`` records the choice in its JSON (its
``model_choice``), which ``sartrust infer --model recommended`` and a protocol's
``trust.model: recommended`` (with ``trust.model_choice``) then read; ``sartrust validate
--model recommended`` chooses on each cell's pilot.
"""

from __future__ import annotations

from dataclasses import dataclass

PAPER = "li-zhang-2024"
DYNAMICS = "trust-dynamics"
RECOMMENDED_ALIAS = "recommended"


@dataclass(frozen=True)
class ModelInfo:
    name: str
    summary: str
    docs: str


MODELS: dict[str, ModelInfo] = {
    PAPER: ModelInfo(
        PAPER,
        "the paper's BREM with a grid filter over trust (Li & Zhang, RA-L 2024)",
        "docs/model.md §1-9",
    ),
    DYNAMICS: ModelInfo(
        DYNAMICS,
        "trust moved by the outcomes the participant sees; commands through the BREM hazard "
        "with a personal rate; reports as noisy measurements; fitted by marginal likelihood",
        "docs/model.md §10",
    ),
}
DEFAULT = PAPER
NAMES: tuple[str, ...] = (*MODELS, RECOMMENDED_ALIAS)


def resolve(name: str | None, choice: str | None = None) -> str:
    """A model name as given (None: the default; ``recommended``: the model of `choice`, a
    pilot's ``model_choice``); ValueError for an unknown name, or ``recommended`` without a
    choice."""
    if name is None:
        return DEFAULT
    if name == RECOMMENDED_ALIAS:
        if choice is None:
            raise ValueError(
                "recommended is chosen on a pilot's held-out reports: run `sartrust fit "
                "--model recommended` on the pilot and give its model_choice"
            )
        return resolve(choice)
    if name not in MODELS:
        raise ValueError(f"unknown trust model {name!r}; one of {', '.join(NAMES)}")
    return name


__all__ = [
    "DEFAULT",
    "DYNAMICS",
    "MODELS",
    "NAMES",
    "PAPER",
    "RECOMMENDED_ALIAS",
    "ModelInfo",
    "resolve",
]
