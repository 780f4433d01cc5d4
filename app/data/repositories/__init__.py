"""Every query of the application, one module per subject: ``trials`` (live trials and their
logs), ``study`` (participants, their answers and trials), ``study_records`` (the studies and
the console's action log), ``accounts`` (experimenters, login sessions, reset links, study
roles), ``login_throttle``, ``monitoring`` (the live monitor's reads), ``exports`` and
``export_logs`` (the export's reads), ``simulation`` (the simulation's analyses of a simulated
study). Functions take an open ``Session`` and never commit: the
caller owns the transaction (and the thread it runs in). Reads of several columns return named
records (``NamedTuple``), not positional tuples.

``tests/data/test_query_sites.py`` fails when a module outside ``app/data`` builds or runs a
statement (the modules still to move are listed there).
"""
