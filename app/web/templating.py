"""Jinja2 templates (``templates/``) and static files (``static/``), shipped in the package."""

from __future__ import annotations

from fastapi.templating import Jinja2Templates

from app.shipped import shipped_dir

TEMPLATES_DIR = shipped_dir("templates")
STATIC_DIR = shipped_dir("static")

templates = Jinja2Templates(directory=str(TEMPLATES_DIR))

__all__ = ["STATIC_DIR", "TEMPLATES_DIR", "templates"]
