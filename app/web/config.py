"""The server's one settings object (environment variables ``SARTRUST_*``, then CLI flags)."""

from __future__ import annotations

import hmac
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.live.hosting.leases import HostingSettings
from app.live.settings import LiveSettings
from app.web.limits import ClientLimits

DEFAULT_DATABASE_URL = "sqlite:///./sartrust.sqlite"
MIN_SECRET_KEY = 32
#: values copied from examples; refused outside development like a missing key
INSECURE_SECRET_KEYS = frozenset({"", "changeme", "change-me", "secret", "dev", "development"})


class PrometheusSettings(BaseModel):
    """``SARTRUST_PROMETHEUS__TOKEN`` / ``__LISTEN`` / ``__PEERS``."""

    token: SecretStr | None = Field(
        None, description="serve /metrics on the server's port to 'Authorization: Bearer TOKEN'"
    )
    listen: str | None = Field(
        None,
        description="HOST:PORT: serve the metrics there, without a token (e.g. 127.0.0.1:9464)",
    )

    peers: str | None = Field(
        None,
        description="the other workers of this server as comma-separated base URLs "
        "(http://127.0.0.1:8002,...): /metrics adds up theirs with this one's (set by "
        "--workers for its workers)",
    )

    @field_validator("peers")
    @classmethod
    def _urls(cls, v: str | None) -> str | None:
        if v is None:
            return v
        for url in v.split(","):
            if not url.strip().startswith(("http://", "https://")):
                raise ValueError(f"peers must be base URLs (http://HOST:PORT), not {url!r}")
        return v

    def peer_urls(self) -> list[str]:
        if not self.peers:
            return []
        return [u.strip().rstrip("/") for u in self.peers.split(",") if u.strip()]

    @field_validator("token")
    @classmethod
    def _long_enough(cls, v: SecretStr | None) -> SecretStr | None:
        if v is not None and len(v.get_secret_value()) < 16:
            raise ValueError("the metrics token needs at least 16 characters")
        return v

    @field_validator("listen")
    @classmethod
    def _host_port(cls, v: str | None) -> str | None:
        if v is None:
            return v
        host, sep, port = v.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError(f"listen must be HOST:PORT, e.g. 127.0.0.1:9464, not {v!r}")
        return v

    def address(self, offset: int = 0) -> tuple[str, int] | None:
        if self.listen is None:
            return None
        host, _, port = self.listen.rpartition(":")
        return host.strip("[]"), int(port) + offset

    def token_ok(self, authorization: str | None) -> bool:
        if self.token is None or not authorization:
            return False
        scheme, _, given = authorization.partition(" ")
        want = self.token.get_secret_value()
        return scheme.lower() == "bearer" and hmac.compare_digest(given.strip(), want)


class InsecureConfiguration(RuntimeError):
    """The server must not start with these settings (the message says how to fix them)."""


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
    protocol: Path | None = Field(
        None, description="study protocol file (default: study_protocols/li-zhang-2024.yaml)"
    )
    live: LiveSettings = Field(default_factory=LiveSettings)
    hosting: HostingSettings = Field(
        default_factory=HostingSettings,
        description="several worker processes on one PostgreSQL database (docs/deploy.md)",
    )
    port: int | None = Field(None, description="the port this process serves (its worker name)")
    limits: ClientLimits = Field(
        default_factory=ClientLimits, description="per-client-address limits (app/web/limits.py)"
    )
    forwarded_allow_ips: str | None = Field(
        None,
        description="addresses of the reverse proxies whose X-Forwarded-For and "
        "X-Forwarded-Proto are believed (comma-separated addresses or networks, e.g. "
        "'127.0.0.1' for a proxy on this machine); default none: every limit counts the "
        "address the connection comes from",
    )
    prometheus: PrometheusSettings = Field(
        default_factory=PrometheusSettings,
        description="Prometheus metrics: behind a token on /metrics, or on an address of their "
        "own (app/web/prometheus.py)",
    )
    log_format: Literal["text", "json"] = Field(
        "text", description="the server's log lines: text, or one JSON object per line"
    )
    metrics_enabled: bool = Field(
        False, description="expose /api/metrics (tick lateness, ack latency) for bench/load.py"
    )
    migrate_on_start: bool = True
    secret_key: SecretStr | None = Field(
        None,
        description="signs the console's cookies and CSRF tokens; required outside development "
        "(a random one per process in development)",
    )
    public_url: str | None = Field(
        None, description="the server's address as browsers reach it (for the printed setup link)"
    )
    console_idle_minutes: float = Field(60.0, gt=0, description="a login ends after this idle time")
    console_session_hours: float = Field(12.0, gt=0, description="a login ends after this at most")
    console_streams_per_login: int = Field(
        8, ge=1, description="live views (monitor and trial streams) one login may hold open"
    )
    login_failures_per_minute: int = Field(
        5,
        ge=1,
        description="login attempts per account from one address (or from one browser that "
        "logged in to it before) in a minute before 429; a successful login clears them",
    )
    login_attempts_per_address: int = Field(
        20, ge=1, description="login attempts per minute from one address, for any accounts"
    )
    login_unknown_browser_attempts: int = Field(
        10,
        ge=1,
        description="login attempts per minute for one account from browsers that have not "
        "logged in to it before (all addresses together); a known browser is not held back",
    )
    login_concurrent_checks: int = Field(
        2, ge=1, description="password checks one process runs at once; more get 429 at once"
    )
    login_device_days: float = Field(
        180.0, gt=0, description="how long a browser that logged in stays known to the account"
    )

    def check_secret(self) -> None:
        """Refuse to run outside development with a missing, default or short secret key."""
        if self.environment == "development" or self.environment == "test":
            return
        key = self.secret_key.get_secret_value() if self.secret_key is not None else ""
        if key in INSECURE_SECRET_KEYS or len(key) < MIN_SECRET_KEY:
            raise InsecureConfiguration(
                f"SARTRUST_ENVIRONMENT={self.environment} needs a secret key of at least "
                f"{MIN_SECRET_KEY} random characters (not a default). Set one, e.g.\n"
                "    export SARTRUST_SECRET_KEY=\"$(python3 -c 'import secrets; "
                "print(secrets.token_urlsafe(48))')\"\n"
                "and keep it (changing it logs every experimenter out)."
            )


__all__ = ["DEFAULT_DATABASE_URL", "InsecureConfiguration", "PrometheusSettings", "Settings"]
