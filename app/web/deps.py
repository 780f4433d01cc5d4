"""Dependency aliases for the routers (``Annotated`` style)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends
from starlette.requests import HTTPConnection

from app.live.manager import LiveManager
from app.web.config import Settings


def get_manager(conn: HTTPConnection) -> LiveManager:
    return conn.app.state.live


def get_settings(conn: HTTPConnection) -> Settings:
    return conn.app.state.settings


ManagerDep = Annotated[LiveManager, Depends(get_manager)]
SettingsDep = Annotated[Settings, Depends(get_settings)]

__all__ = ["ManagerDep", "SettingsDep", "get_manager", "get_settings"]
