"""The value sets of the filter's settings, typed once (no numpy, so the command lines can offer
them as choices without loading the model).

Each is a ``Literal`` type, for :class:`app.trust.settings.FilterSettings` and the signatures,
and the tuple of its values, for checks and ``choices=``.
"""

from __future__ import annotations

from typing import Literal, get_args

#: trust effects: one ``trust`` coefficient (the paper), or ``trust_inquire``/``trust_instruct``
Effects = Literal["shared", "type_specific"]
#: the prior over trust: uniform, or centred on the trust reported after practice
Prior = Literal["uniform", "reported"]
#: the predict step: the paper's mixing with the uniform law, or slow Gaussian drift + sudden change
DriftModel = Literal["uniform", "mixture"]

EFFECTS: tuple[Effects, ...] = get_args(Effects)
PRIORS: tuple[Prior, ...] = get_args(Prior)
DRIFT_MODELS: tuple[DriftModel, ...] = get_args(DriftModel)

__all__ = ["DRIFT_MODELS", "EFFECTS", "PRIORS", "DriftModel", "Effects", "Prior"]
