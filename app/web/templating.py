"""Jinja2 templates (``templates/``) and static files (``static/``) of the repository."""

from __future__ import annotations

from fastapi.templating import Jinja2Templates

from app.data.db import REPO_ROOT

TEMPLATES_DIR = REPO_ROOT / "templates"
STATIC_DIR = REPO_ROOT / "static"

templates = Jinja2Templates(directory=str(TEMPLATES_DIR))

__all__ = ["STATIC_DIR", "TEMPLATES_DIR", "templates"]
