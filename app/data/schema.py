"""The complete schema: every table module imported, so ``metadata`` holds all tables.

Alembic's environment and the schema tests use this metadata; code that only needs some tables
imports their module directly.
"""

from __future__ import annotations

from app.data import console_models, hosting_models, models, study_models, synthetic_models
from app.data.base import Base

metadata = Base.metadata

__all__ = [
    "console_models",
    "hosting_models",
    "metadata",
    "models",
    "study_models",
    "synthetic_models",
]
