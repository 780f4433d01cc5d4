"""URLs built from route names, so a route's path is written once (in its decorator)."""

from __future__ import annotations

from starlette.requests import Request


def websocket_url(request: Request, name: str, **path_params: str) -> str:
    """The path of websocket route ``name``, relative to the site: the page's script makes it
    ``ws://`` or ``wss://`` on the page's own host (``resolveWsUrl``). Nothing of the request's
    ``Host`` header is copied into the page, so a forged one cannot point it elsewhere."""
    path = str(request.app.url_path_for(name, **path_params))
    return request.scope.get("root_path", "").rstrip("/") + path


__all__ = ["websocket_url"]
