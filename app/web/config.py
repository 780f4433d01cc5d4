"""The server's one settings object (environment variables ``SARTRUST_*``, then CLI flags)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.live.settings import LiveSettings

DEFAULT_DATABASE_URL = "sqlite:///./sartrust.sqlite"


class Settings(BaseSettings):
    """Server configuration. Nested live knobs: ``SARTRUST_LIVE__TIME_SCALE=10`` and so on."""

    model_config = SettingsConfigDict(
        env_prefix="SARTRUST_", env_nested_delimiter="__", extra="ignore"
    )

    environment: Literal["development", "production", "test"] = "development"
    database_url: str = Field(
        DEFAULT_DATABASE_URL, description="any SQLAlchemy URL; default a SQLite file in the cwd"
    )
    sqlite_synchronous: Literal["FULL", "NORMAL"] = Field(
        "FULL",
        description="SQLite synchronous pragma under WAL: FULL survives power loss, NORMAL a "
        "process crash only",
    )
    protocol: Path | None = Field(None, description="study protocol file (loaded by issue 5)")
    live: LiveSettings = Field(default_factory=LiveSettings)
    metrics_enabled: bool = Field(
        False, description="expose /api/metrics (tick lateness, ack latency) for bench/load.py"
    )
    migrate_on_start: bool = True


__all__ = ["DEFAULT_DATABASE_URL", "Settings"]
