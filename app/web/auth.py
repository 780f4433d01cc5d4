"""The experimenter guard: login cookie, CSRF tokens, and the dependency every console route uses.

- The login cookie holds a random session token signed with the server's secret key
  (itsdangerous): a forged or altered cookie is refused without a database look-up; a signed one
  is then checked against the stored session (logout, idle expiry and account removal end it on
  the server). HttpOnly, SameSite=Lax, Secure when the request came over https.
- CSRF: every experimenter form carries ``csrf_token`` and every script request the
  ``X-CSRF-Token`` header, an HMAC of the session token (before login: of a signed random
  cookie), so another site can neither read nor forge it. A state-changing request to a guarded
  route without the right token gets 403 and changes nothing.
- :func:`require_experimenter` is the guard. Unauthenticated requests get 401 (JSON) or, for a
  browser asking for a page, a redirect to ``/login``. ``tests/web/test_route_guard.py`` walks the
  route table: a route is either on the short list of participant routes or depends on it.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import hmac
import os
import secrets
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import timedelta
from typing import Annotated, Any, TypeVar
from urllib.parse import quote

from fastapi import Depends, FastAPI, HTTPException, Request
from fastapi.responses import JSONResponse, RedirectResponse, Response
from itsdangerous import BadSignature, Signer, TimestampSigner
from starlette.concurrency import run_in_threadpool
from starlette.requests import HTTPConnection

from app.console import accounts
from app.console.accounts import LoginSession
from app.console.throttle import RefusalCache
from app.web.config import Settings

SESSION_COOKIE = "sartrust_session"
PRE_COOKIE = "sartrust_pre"  # anonymous CSRF seed of the login and setup forms
DEVICE_COOKIE = "sartrust_device"  # this browser logged in to an account before (OWASP)
CSRF_FIELD = "csrf_token"
CSRF_HEADER = "x-csrf-token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: the niceness of the password checks' threads: an argon2 check takes a core for tens of
#: milliseconds, and the live games' threads must win it (Linux sets it per thread)
CHECK_NICE = 10

T = TypeVar("T")


def _lower_priority() -> None:
    # not Linux, or not allowed: the check runs at the server's priority
    with contextlib.suppress(AttributeError, OSError):
        tid = threading.get_native_id()  # a server already nicer than that stays so
        os.setpriority(os.PRIO_PROCESS, tid, max(CHECK_NICE, os.getpriority(os.PRIO_PROCESS, tid)))


class LoginRequired(Exception):
    """No valid login session: 401, or a redirect to the login page for a browser's page."""


class CsrfRejected(Exception):
    """A state-changing request without the right CSRF token: 403, nothing done."""


@dataclass(frozen=True, slots=True)
class LoginLimits:
    """Login attempts per minute (``app.console.throttle``) and checks at once."""

    per_account_address: int = 5
    per_address: int = 20
    per_account_unknown_browser: int = 10
    concurrent_checks: int = 2
    device_days: float = 180.0


@dataclass
class Auth:
    """The guard's state on ``app.state.auth``: keys, limits, the one-time setup token."""

    secret: bytes
    idle: timedelta
    lifetime: timedelta
    login_limits: LoginLimits = field(default_factory=LoginLimits)
    setup_token: str | None = None
    generated_secret: bool = False
    #: password checks running now in this process, and the most seen at once
    checking: int = 0
    peak_checking: int = 0
    refused: RefusalCache = field(default_factory=RefusalCache)
    _checker: ThreadPoolExecutor | None = field(default=None, init=False, repr=False)
    _signer: Signer = field(init=False)
    _device_signer: TimestampSigner = field(init=False)

    def __post_init__(self) -> None:
        self._signer = Signer(self.secret, salt="sartrust.session")
        self._device_signer = TimestampSigner(self.secret, salt="sartrust.device")

    @classmethod
    def from_settings(cls, settings: Settings) -> Auth:
        settings.check_secret()
        key = settings.secret_key.get_secret_value() if settings.secret_key else ""
        generated = not key
        if generated:  # development: logins last as long as the process
            key = secrets.token_urlsafe(48)
        return cls(
            secret=key.encode(),
            idle=timedelta(minutes=settings.console_idle_minutes),
            lifetime=timedelta(hours=settings.console_session_hours),
            login_limits=LoginLimits(
                per_account_address=settings.login_failures_per_minute,
                per_address=settings.login_attempts_per_address,
                per_account_unknown_browser=settings.login_unknown_browser_attempts,
                concurrent_checks=settings.login_concurrent_checks,
                device_days=settings.login_device_days,
            ),
            generated_secret=generated,
        )

    # -- password checks at once ------------------------------------------------------------
    def start_check(self) -> bool:
        """Take a password-check slot (the event loop's thread only); False if all are busy."""
        if self.checking >= self.login_limits.concurrent_checks:
            return False
        self.checking += 1
        self.peak_checking = max(self.peak_checking, self.checking)
        return True

    def end_check(self) -> None:
        self.checking -= 1

    async def in_checker(self, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)`` in one of the password checks' threads (as many as checks may run at
        once), at a lower CPU priority than the server's other threads."""
        if self._checker is None:
            self._checker = ThreadPoolExecutor(
                max_workers=max(1, self.login_limits.concurrent_checks),
                thread_name_prefix="sartrust-login",
                initializer=_lower_priority,
            )
        return await asyncio.get_running_loop().run_in_executor(self._checker, fn, *args)

    def close(self) -> None:
        if self._checker is not None:
            self._checker.shutdown(wait=False)
            self._checker = None

    # -- the device cookie (OWASP "slow down online guessing with device cookies") ----------
    def _owner(self, email: str) -> str:
        return hashlib.sha256(b"device:" + email.encode()).hexdigest()[:32]

    def device_cookie(self, email: str) -> str:
        """A signed, dated cookie value: this browser logged in to ``email`` (which it names
        only by a digest)."""
        return self._device_signer.sign(
            f"{self._owner(email)}-{secrets.token_urlsafe(16)}"
        ).decode()

    def device_of(self, cookie: str | None, email: str) -> str | None:
        """The nonce of a valid device cookie for ``email``, else None."""
        if not cookie or len(cookie) > 512:
            return None
        try:
            value = self._device_signer.unsign(
                cookie, max_age=int(self.login_limits.device_days * 86400)
            ).decode()
        except BadSignature:
            return None
        owner, _, nonce = value.partition("-")
        return nonce if nonce and hmac.compare_digest(owner, self._owner(email)) else None

    # -- cookie values -----------------------------------------------------------------------
    def sign(self, value: str) -> str:
        return self._signer.sign(value).decode()

    def unsign(self, cookie: str | None) -> str | None:
        if not cookie or len(cookie) > 512:
            return None
        try:
            return self._signer.unsign(cookie).decode()
        except BadSignature:
            return None

    def csrf_for(self, seed: str) -> str:
        return hmac.new(self.secret, b"csrf:" + seed.encode(), hashlib.sha256).hexdigest()

    def csrf_ok(self, seed: str | None, token: str | None) -> bool:
        if not seed or not token:
            return False
        return hmac.compare_digest(self.csrf_for(seed), token)

    # -- setup link ----------------------------------------------------------------------------
    def new_setup_token(self) -> str:
        self.setup_token = secrets.token_urlsafe(24)
        return self.setup_token

    def setup_ok(self, token: str | None) -> bool:
        return (
            self.setup_token is not None
            and token is not None
            and hmac.compare_digest(self.setup_token, token)
        )


def get_auth(conn: HTTPConnection) -> Auth:
    return conn.app.state.auth


def client_address(conn: HTTPConnection) -> str:
    return conn.client.host if conn.client is not None else "unknown"


def set_login_cookie(request: Request, response: Response, auth: Auth, token: str) -> None:
    response.set_cookie(
        SESSION_COOKIE,
        auth.sign(token),
        httponly=True,
        samesite="lax",
        secure=request.url.scheme == "https",
        path="/",
    )


def set_device_cookie(request: Request, response: Response, auth: Auth, email: str) -> None:
    response.set_cookie(
        DEVICE_COOKIE,
        auth.device_cookie(email),
        max_age=int(auth.login_limits.device_days * 86400),
        httponly=True,
        samesite="strict",
        secure=request.url.scheme == "https",
        path="/login",
    )


def clear_login_cookie(response: Response) -> None:
    response.delete_cookie(SESSION_COOKIE, path="/", httponly=True, samesite="lax")


def new_pre_seed() -> str:
    return secrets.token_urlsafe(16)


def set_pre_cookie(request: Request, response: Response, auth: Auth, seed: str) -> None:
    response.set_cookie(
        PRE_COOKIE,
        auth.sign(seed),
        httponly=True,
        samesite="strict",
        secure=request.url.scheme == "https",
        path="/",
    )


async def sent_csrf(request: Request) -> str | None:
    token = request.headers.get(CSRF_HEADER)
    if token:
        return token
    content_type = request.headers.get("content-type", "")
    if content_type.startswith(("application/x-www-form-urlencoded", "multipart/form-data")):
        form = await request.form()  # cached: the route reads the same parsed form
        value = form.get(CSRF_FIELD)
        return value if isinstance(value, str) else None
    return None


def _find(request: Request, token: str) -> tuple[LoginSession, bool] | None:
    auth = get_auth(request)
    with request.app.state.live.sessions() as s:
        return accounts.find_session(s, token, idle=auth.idle, lifetime=auth.lifetime)


def _touch(request: Request, session_id: int) -> None:
    with request.app.state.live.sessions.begin() as s:
        accounts.touch_session(s, session_id)


async def require_experimenter(request: Request) -> LoginSession:
    """The guard of every experimenter route: a valid login, and CSRF on state changes."""
    auth = get_auth(request)
    token = auth.unsign(request.cookies.get(SESSION_COOKIE))
    if token is None:
        raise LoginRequired
    found = await run_in_threadpool(_find, request, token)
    if found is None:
        raise LoginRequired
    login, stale = found
    if request.method not in SAFE_METHODS and not auth.csrf_ok(token, await sent_csrf(request)):
        raise CsrfRejected
    if stale:
        await run_in_threadpool(_touch, request, login.session_id)
    request.state.experimenter = login
    request.state.csrf_token = auth.csrf_for(token)
    return login


ExperimenterDep = Annotated[LoginSession, Depends(require_experimenter)]
GUARD = Depends(require_experimenter)


async def require_admin(login: ExperimenterDep) -> LoginSession:
    """The guard of the admin's routes (accounts, the server's metrics): an admin's login."""
    if not login.is_admin:
        raise HTTPException(403, "only an admin account may do this")
    return login


AdminDep = Annotated[LoginSession, Depends(require_admin)]


def _wants_page(request: Request) -> bool:
    return request.method == "GET" and "text/html" in request.headers.get("accept", "")


def install(app: FastAPI, settings: Settings) -> None:
    """The guard's state and its two exception handlers."""
    app.state.auth = Auth.from_settings(settings)

    @app.exception_handler(LoginRequired)
    async def _login_required(request: Request, exc: LoginRequired) -> Response:
        if _wants_page(request):
            target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
            return RedirectResponse(f"/login?next={quote(target, safe='')}", status_code=303)
        return JSONResponse(
            {"detail": "login required"},
            status_code=401,
            headers={"WWW-Authenticate": 'Cookie realm="sartrust console"'},
        )

    @app.exception_handler(CsrfRejected)
    async def _csrf_rejected(request: Request, exc: CsrfRejected) -> Response:
        text = "missing or wrong CSRF token: reload the page and try again; nothing was changed"
        if CSRF_HEADER in request.headers or "text/html" not in request.headers.get("accept", ""):
            return JSONResponse({"detail": text}, status_code=403)
        from app.web.errors import Action, message_page

        return message_page(
            request,
            403,
            "This form has expired",
            "The form was not sent from this console's current page, so nothing was changed. "
            "Please go back, reload the page and try again.",
            actions=[Action("Back to the console", "/console", primary=True)],
        )


__all__ = [
    "CSRF_FIELD",
    "DEVICE_COOKIE",
    "GUARD",
    "AdminDep",
    "Auth",
    "CsrfRejected",
    "ExperimenterDep",
    "LoginLimits",
    "LoginRequired",
    "client_address",
    "get_auth",
    "install",
    "require_admin",
    "require_experimenter",
]
