"""Row builders: each yields the rows of one exported file, sorted.

A file's builder ``*_rows(s, scope)`` reads named records through the export's repositories
(:mod:`app.data.repositories.exports`; the per-trial logs, streamed one trial at a time through
the ``(trial_id, tick, position)`` indexes, through :mod:`app.data.repositories.export_logs`, so
memory stays flat in the number of events) and hands them to a pure ``*_table`` function that
yields tuples in the column order of :mod:`app.data.export.columns` (the widest rows are built
by column name, :func:`~app.data.export.scope.in_columns`). The :class:`Scope` (which
participants and trials) is loaded once with :func:`load_scope`. Values are Python values (str,
int, float, bool, datetime, None); formatting is the writers' job, so the same rows feed CSV,
the JSON bundle and the console.

Row order: participants by code; a participant's trials in the order they were created (a
replacement right after the trial it replaces); a trial's rows in log order (tick, position).
The builders live by subject — :mod:`~app.data.export.participant_rows` (participants, pages,
surveys, fits, trust), :mod:`~app.data.export.trial_rows` (trials and the per-trial logs),
:mod:`~app.data.export.wide_rows` (the analysis-ready table) — over the scope of
:mod:`~app.data.export.scope`; this module is their index. Call the builders inside one read
transaction (:func:`app.data.export.run.snapshot`) so that an export taken while trials run is
consistent.
"""

from __future__ import annotations

from app.data.export.participant_rows import (
    console_action_rows,
    fit_rows,
    interaction_rows,
    page_rows,
    participant_rows,
    survey_rows,
    trust_rows,
    visitor_rows,
)
from app.data.export.scope import (
    ParticipantRef,
    Row,
    Scope,
    StudyInfo,
    TrialRef,
    load_scope,
    studies_in,
    utc,
)
from app.data.export.trial_rows import (
    autonomy_rows,
    event_rows,
    exposure_rows,
    game_event_rows,
    input_rows,
    latent_rows,
    outcome_rows,
    trial_rows,
    window_rows,
)
from app.data.export.wide_rows import scope_wide_table, wide_rows

__all__ = [
    "ParticipantRef",
    "Row",
    "Scope",
    "StudyInfo",
    "TrialRef",
    "autonomy_rows",
    "console_action_rows",
    "event_rows",
    "exposure_rows",
    "fit_rows",
    "game_event_rows",
    "input_rows",
    "interaction_rows",
    "latent_rows",
    "load_scope",
    "outcome_rows",
    "page_rows",
    "participant_rows",
    "scope_wide_table",
    "studies_in",
    "survey_rows",
    "trial_rows",
    "trust_rows",
    "utc",
    "visitor_rows",
    "wide_rows",
    "window_rows",
]
