"""Every query and write of the application, one module per subject: ``trials`` (live trials
and their logs), ``study`` (participants, their answers, moves, outcomes and trials),
``study_records`` (the studies and the console's action log), ``accounts`` (experimenters, login
sessions, reset links, study roles), ``login_throttle``, ``monitoring`` (the live monitor's
reads), ``exports`` and ``export_logs`` (the export's reads), ``trial_writes`` (the live
writer's batched statements), ``hosting`` (shared hosting: heartbeats, trial leases, advisory
locks) and ``simulation`` (the synthetic participants' latent trust and the simulation's
analyses of a simulated study). Functions take an open ``Session`` (or, for the
writer and the hosting, a ``Connection``) and never commit: the caller owns the transaction
(and the thread it runs in); the exceptions are named in their module (a worker's name lock and
heartbeat commit on its own connection). Reads of several columns return named records
(``NamedTuple``), not positional tuples.

``tests/data/test_query_sites.py`` fails when a module outside the repositories builds or runs
a statement or hands rows to a session (``add``, ``add_all``, ``delete``, ``merge``); only the
engine's plumbing, ``app/data/db.py`` and ``app/data/backup.py``, runs its own.
"""
