"""Queries, one module per area: ``trials`` (live trials and their logs) and ``study``
(participants, their answers and trials). Functions take an open ``Session`` and never commit:
the caller owns the transaction (and the thread it runs in)."""
