"""Jinja2 templates (``templates/``) and static files (``static/``), shipped in the package.

The templates speak the participant's language through Jinja2's i18n extension: ``{% trans
%}`` blocks and ``_()`` look their text up in the catalog of the page's ``language`` (see
:func:`page_language`), so one set of templates serves every language (app/i18n)."""

from __future__ import annotations

from typing import Any

from fastapi.templating import Jinja2Templates
from jinja2 import pass_context
from jinja2.runtime import Context
from starlette.requests import Request

from app import i18n
from app.shipped import shipped_dir
from app.web.client import server_values_json

TEMPLATES_DIR = shipped_dir("templates")
STATIC_DIR = shipped_dir("static")


def page_language(request: Request) -> str:
    """The language of a page: the study's the request belongs to (set on ``request.state``
    by the study routes), else the default study's; the console's pages are in English."""
    chosen = getattr(request.state, "language", None)
    if isinstance(chosen, str):
        return chosen
    if request.url.path.startswith(("/console", "/api")):
        return i18n.SOURCE_LANGUAGE
    app = request.scope.get("app")  # none: a page made outside the app (proxy_pages.py)
    state = getattr(app, "state", None)
    default = getattr(getattr(state, "studies", None), "default", None)
    protocol = getattr(default, "protocol", None) or getattr(state, "protocol", None)
    language = getattr(protocol, "language", i18n.SOURCE_LANGUAGE)
    return language if isinstance(language, str) else i18n.SOURCE_LANGUAGE


def _language_context(request: Request) -> dict[str, Any]:
    return {"language": page_language(request)}


@pass_context
def _gettext(context: Context, message: str) -> str:
    return i18n.translate(context.get("language") or i18n.SOURCE_LANGUAGE, message)


@pass_context
def _ngettext(context: Context, singular: str, plural: str, n: int) -> str:
    return i18n.translate_plural(
        context.get("language") or i18n.SOURCE_LANGUAGE, singular, plural, n
    )


@pass_context
def _client_strings(context: Context) -> dict[str, str]:
    """What the game page's script shows, in the page's language (its JSON data block)."""
    return i18n.client_catalog(context.get("language") or i18n.SOURCE_LANGUAGE)


templates = Jinja2Templates(directory=str(TEMPLATES_DIR), context_processors=[_language_context])
templates.env.add_extension("jinja2.ext.i18n")
# a {% trans %} block's line breaks and indentation are one space (babel.cfg extracts it so)
templates.env.policies["ext.i18n.trimmed"] = True
templates.env.globals["client_strings"] = _client_strings
templates.env.globals["server_values"] = server_values_json
templates.env.install_gettext_callables(_gettext, _ngettext, newstyle=False)  # type: ignore[attr-defined]  # added by the i18n extension

__all__ = ["STATIC_DIR", "TEMPLATES_DIR", "page_language", "templates"]
