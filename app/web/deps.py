"""Dependency aliases for the routers (``Annotated`` style)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends
from starlette.requests import HTTPConnection

from app.live.manager import LiveManager
from app.web.config import Settings
from app.web.limits import RateLimiter


def get_manager(conn: HTTPConnection) -> LiveManager:
    return conn.app.state.live


def get_settings(conn: HTTPConnection) -> Settings:
    return conn.app.state.settings


def get_limiter(conn: HTTPConnection) -> RateLimiter:
    return conn.app.state.limiter


ManagerDep = Annotated[LiveManager, Depends(get_manager)]
LimiterDep = Annotated[RateLimiter, Depends(get_limiter)]
SettingsDep = Annotated[Settings, Depends(get_settings)]

__all__ = ["LimiterDep", "ManagerDep", "SettingsDep", "get_limiter", "get_manager", "get_settings"]
