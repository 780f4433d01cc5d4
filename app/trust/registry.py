"""The trust models by name, and which one the validity table recommends.

``li-zhang-2024`` is the paper's relational event model and filter (docs/model.md §1–9), the
default wherever the paper is reproduced: the default protocol, and ``sartrust fit`` /
``infer`` / ``validate`` without ``--model``. ``trust-dynamics`` is trust moved by what the
participant sees (docs/model.md §10). ``recommended`` names the model with the lowest RMSE on
the validity table (docs/validity.md; a test reads the table and checks this name).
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
#: the best model on docs/validity.md (lowest RMSE on the experience-driven generators)
RECOMMENDED = DYNAMICS
NAMES: tuple[str, ...] = (*MODELS, RECOMMENDED_ALIAS)


def resolve(name: str | None) -> str:
    """A model name as given (None: the default; ``recommended``: RECOMMENDED); ValueError
    for an unknown name."""
    if name is None:
        return DEFAULT
    if name == RECOMMENDED_ALIAS:
        return RECOMMENDED
    if name not in MODELS:
        raise ValueError(f"unknown trust model {name!r}; one of {', '.join(NAMES)}")
    return name


__all__ = [
    "DEFAULT",
    "DYNAMICS",
    "MODELS",
    "NAMES",
    "PAPER",
    "RECOMMENDED",
    "RECOMMENDED_ALIAS",
    "ModelInfo",
    "resolve",
]
