"""The Bayesian relational event model (SPEC §3): statistics, likelihood, fit, filter, risk.

Names are imported lazily, so that ``import app.trust`` (and ``sartrust fit --help``) does not
load numpy until it is needed. The main entry points:

- ``TrustFilter`` (live, one window at a time) and ``run_filter`` (whole trials);
- ``fit_trials`` / ``ground`` (grounding) and ``fit_brem`` on a ``Design``;
- ``TrialLog``, ``RelationalEvent``, ``StatisticsTracker``, ``trust_level``.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "RelationalEvent": "app.trust.events",
    "StatisticsTracker": "app.trust.statistics",
    "STATISTIC_NAMES": "app.trust.statistics",
    "TrialLog": "app.trust.design",
    "Design": "app.trust.design",
    "build_design": "app.trust.design",
    "FitResult": "app.trust.fit",
    "fit_brem": "app.trust.fit",
    "loglike": "app.trust.fit",
    "score": "app.trust.fit",
    "hessian": "app.trust.fit",
    "fit_trials": "app.trust.grounding",
    "ground": "app.trust.grounding",
    "Grounding": "app.trust.grounding",
    "TrustFilter": "app.trust.filter",
    "WindowResult": "app.trust.filter",
    "run_filter": "app.trust.offline",
    "window_bounds": "app.trust.offline",
    "prior_distribution": "app.trust.priors",
    "trust_level": "app.trust.risk",
    "parse_risk": "app.trust.risk",
    "GRID": "app.trust.risk",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'app.trust' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
