"""Jinja2 page templates, shipped in the package as app.templates (app/shipped.py)."""
