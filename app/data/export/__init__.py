"""Study data out: tidy CSV files with a Frictionless Data Package and a codebook.

- ``columns``: the one description of every exported file and column (type, unit, allowed
  values, keys); ``datapackage.json``, ``codebook.md`` and ``docs/data.md`` are rendered from it;
- ``rows``: pure row builders, each yielding the sorted rows of one file from a SQLAlchemy
  session, so the same rows feed CSV, the JSON bundle and the console;
- ``writers``: CSV and JSON writers with fixed number formatting (byte-identical exports);
- ``app.analysis.cli`` serves the ``sartrust export`` command.
"""
