"""Login, logout and the one-time setup of the first account (``/login``, ``/logout``, ``/setup``).

The login form is rate-limited per account and per client address: after
``login_failures_per_minute`` wrong passwords within a minute, further attempts get a 429 page
(with ``Retry-After``) until the oldest failure is a minute old, whether or not the password is
right.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Form, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from starlette.concurrency import run_in_threadpool

from app.console import accounts
from app.console.accounts import AccountError
from app.web import auth as guard
from app.web.auth import GUARD, Auth, get_auth
from app.web.errors import Action, message_page
from app.web.templating import templates

router = APIRouter(tags=["console"], include_in_schema=False)


def safe_next(target: str | None) -> str:
    """Only a path of this site (no scheme, no host, no protocol-relative URL)."""
    if not target or not target.startswith("/") or target.startswith(("//", "/\\")):
        return "/console"
    return target


def _render(
    request: Request, name: str, context: dict[str, Any], *, status: int = 200, seed: str
) -> HTMLResponse:
    auth = get_auth(request)
    context = {"csrf_token": auth.csrf_for(seed), **context}
    return templates.TemplateResponse(request, name, context, status_code=status)


def _form_page(request: Request, name: str, context: dict[str, Any], status: int = 200) -> Response:
    """A form page before login: its CSRF token is tied to this browser's anonymous cookie."""
    auth = get_auth(request)
    seed = auth.unsign(request.cookies.get(guard.PRE_COOKIE))
    fresh = seed is None
    if seed is None:
        seed = guard.new_pre_seed()
    response = _render(request, name, context, status=status, seed=seed)
    if fresh:
        guard.set_pre_cookie(request, response, auth, seed)
    return response


def too_many(request: Request, retry_after: int) -> Response:
    return message_page(
        request,
        429,
        "Too many attempts",
        "Too many wrong passwords for this account or from this address within a minute. "
        "Please wait, then log in again.",
        actions=[Action("Back to the login page", "/login", primary=True)],
        headers={"Retry-After": str(retry_after)},
    )


def _pre_ok(request: Request, auth: Auth, token: str) -> bool:
    return auth.csrf_ok(auth.unsign(request.cookies.get(guard.PRE_COOKIE)), token)


# -- login ---------------------------------------------------------------------------------
@router.get("/login", response_class=HTMLResponse, name="login")
async def login_page(request: Request, next: str | None = None) -> Response:
    return _form_page(request, "console/login.html", {"next": safe_next(next), "error": None})


def _authenticate(request: Request, email: str, password: str) -> str | None:
    with request.app.state.live.sessions.begin() as s:
        account = accounts.authenticate(s, email=email, password=password)
        if account is None:
            return None
        return accounts.start_session(s, account, client=guard.client_address(request))


@router.post("/login", name="login_submit")
async def login_submit(
    request: Request,
    email: Annotated[str, Form(max_length=254)] = "",
    password: Annotated[str, Form(max_length=accounts.MAX_PASSWORD)] = "",
    csrf_token: Annotated[str, Form(max_length=128)] = "",
    next: Annotated[str, Form(max_length=2048)] = "/console",
) -> Response:
    auth = get_auth(request)
    if not _pre_ok(request, auth, csrf_token):
        raise guard.CsrfRejected
    account_key = "account:" + email.strip().lower()
    client_key = "client:" + guard.client_address(request)
    waits = [
        w
        for w in (
            auth.limiter_accounts.retry_after(account_key),
            auth.limiter_clients.retry_after(client_key),
        )
        if w
    ]
    if waits:
        return too_many(request, max(waits))
    token = await run_in_threadpool(_authenticate, request, email, password)
    if token is None:
        auth.limiter_accounts.fail(account_key)
        auth.limiter_clients.fail(client_key)
        return _form_page(
            request,
            "console/login.html",
            {"next": safe_next(next), "error": "Wrong email or password.", "email": email},
            status=401,
        )
    auth.limiter_accounts.clear(account_key)
    response = RedirectResponse(safe_next(next), status_code=303)
    guard.set_login_cookie(request, response, auth, token)
    return response


def _logout(request: Request, token: str) -> None:
    with request.app.state.live.sessions.begin() as s:
        accounts.end_session(s, token)


@router.post("/logout", name="logout", dependencies=[GUARD])
async def logout(request: Request) -> Response:
    auth = get_auth(request)
    token = auth.unsign(request.cookies.get(guard.SESSION_COOKIE))
    if token is not None:
        await run_in_threadpool(_logout, request, token)
    response = RedirectResponse("/login", status_code=303)
    guard.clear_login_cookie(response)
    return response


# -- first account -------------------------------------------------------------------------
def _no_accounts(request: Request) -> bool:
    with request.app.state.live.sessions() as s:
        return accounts.count_accounts(s) == 0


def _setup_closed(request: Request) -> Response:
    return message_page(
        request,
        404,
        "This setup link is not valid",
        "The link has been used, or the server has restarted since it was printed. Log in, or "
        "add an account with `sartrust admin add EMAIL`.",
        actions=[Action("Log in", "/login", primary=True)],
    )


@router.get("/setup", response_class=HTMLResponse, name="setup")
async def setup_page(request: Request, token: str | None = None) -> Response:
    auth = get_auth(request)
    if not auth.setup_ok(token) or not await run_in_threadpool(_no_accounts, request):
        return _setup_closed(request)
    return _form_page(request, "console/setup.html", {"token": token, "errors": {}})


def _create_first(request: Request, email: str, password: str) -> str:
    with request.app.state.live.sessions.begin() as s:
        if accounts.count_accounts(s):
            raise AccountError("an account exists already: log in instead")
        account = accounts.add_account(s, email=email, password=password)
        return accounts.start_session(s, account, client=guard.client_address(request))


@router.post("/setup", name="setup_submit")
async def setup_submit(
    request: Request,
    token: Annotated[str, Form(max_length=128)] = "",
    email: Annotated[str, Form(max_length=254)] = "",
    password: Annotated[str, Form(max_length=accounts.MAX_PASSWORD)] = "",
    password2: Annotated[str, Form(max_length=accounts.MAX_PASSWORD)] = "",
    csrf_token: Annotated[str, Form(max_length=128)] = "",
) -> Response:
    auth = get_auth(request)
    if not _pre_ok(request, auth, csrf_token):
        raise guard.CsrfRejected
    if not auth.setup_ok(token):
        return _setup_closed(request)
    error = None
    if password != password2:
        error = "The two passwords differ."
    else:
        try:
            session_token = await run_in_threadpool(_create_first, request, email, password)
        except AccountError as exc:
            error = str(exc)
    if error is not None:
        return _form_page(
            request,
            "console/setup.html",
            {"token": token, "error": error, "email": email},
            status=422,
        )
    auth.setup_token = None  # used: the link expires
    response = RedirectResponse("/console", status_code=303)
    guard.set_login_cookie(request, response, auth, session_token)
    return response


__all__ = ["router", "safe_next"]
