"""The one description of every exported file and column.

``datapackage.json`` (a Frictionless Data Package with a Table Schema per file), ``codebook.md``
and the file sections of ``docs/data.md`` are all rendered from :data:`TABLES` (and, for the
protocol-dependent ``participants_wide.csv``, from :func:`wide_table`), so they cannot disagree
with each other or with the files: the writers take their headers from here too.

Types are Table Schema types: ``string``, ``integer``, ``number``, ``boolean`` (``true`` /
``false``), ``datetime`` (ISO 8601, UTC, ``Z``). An empty cell is a missing value.

The tables are described by subject in :mod:`~app.data.export.participant_columns` and
:mod:`~app.data.export.trial_columns`, with the vocabulary of :mod:`~app.data.export.schema`;
this module lists them in the order of the export (:data:`TABLES`).
"""

from __future__ import annotations

from app.data.export.participant_columns import (
    CONSOLE_ACTIONS,
    DEFAULT_WIDE,
    FITS,
    INTERACTIONS,
    PAGES,
    PARTICIPANTS,
    SURVEYS,
    TRUST,
    VISITORS,
    wide_table,
)
from app.data.export.schema import POSTERIOR_GRID, STATISTICS, Column, ForeignKey, Table
from app.data.export.trial_columns import (
    AUTONOMY,
    EVENTS,
    EXPOSURES,
    GAME_EVENTS,
    INPUTS,
    LATENT_TRUST,
    OUTCOMES,
    TRIALS,
    WINDOWS,
)

TABLES: tuple[Table, ...] = (
    PARTICIPANTS,
    PAGES,
    TRIALS,
    EVENTS,
    INPUTS,
    GAME_EVENTS,
    WINDOWS,
    LATENT_TRUST,
    AUTONOMY,
    OUTCOMES,
    EXPOSURES,
    SURVEYS,
    FITS,
    TRUST,
    CONSOLE_ACTIONS,
    INTERACTIONS,
    VISITORS,
)


__all__ = [
    "AUTONOMY",
    "CONSOLE_ACTIONS",
    "DEFAULT_WIDE",
    "EVENTS",
    "EXPOSURES",
    "FITS",
    "GAME_EVENTS",
    "INPUTS",
    "INTERACTIONS",
    "LATENT_TRUST",
    "OUTCOMES",
    "PAGES",
    "PARTICIPANTS",
    "POSTERIOR_GRID",
    "STATISTICS",
    "SURVEYS",
    "TABLES",
    "TRIALS",
    "TRUST",
    "VISITORS",
    "WINDOWS",
    "Column",
    "ForeignKey",
    "Table",
    "wide_table",
]
