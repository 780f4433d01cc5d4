"""Alembic migrations, shipped in the package as app.migrations (app/shipped.py)."""
