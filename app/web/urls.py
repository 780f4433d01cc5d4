"""URLs built from route names, so a route's path is written once (in its decorator)."""

from __future__ import annotations

from starlette.requests import Request


def websocket_url(request: Request, name: str, **path_params: str) -> str:
    """The absolute ``ws://`` (``wss://`` behind https) URL of websocket route ``name``."""
    url = request.url_for(name, **path_params)
    # Starlette already gives a websocket route ws/wss (wss behind https): keep wss
    return str(url.replace(scheme="wss" if url.scheme in ("https", "wss") else "ws"))


__all__ = ["websocket_url"]
