"""Login, logout and the one-time setup of the first account (``/login``, ``/logout``, ``/setup``).

A login attempt costs a bounded amount, and its limits cannot be aimed at a person:

- at most ``login_concurrent_checks`` password checks run at once in a process; an attempt
  beyond gets 429 at once, before anything else is done;
- every attempt is counted in the database *before* its password is checked
  (``app.console.throttle``: shared by every worker, kept across a restart), per minute: from
  one address for any account (``login_attempts_per_address``), and for one account from one
  address (``login_failures_per_minute``) and from all browsers that have not logged in to it
  before (``login_unknown_browser_attempts``);
- a browser that logged in to the account before holds a signed device cookie (OWASP's device
  cookie pattern); its attempts are counted under that cookie only
  (``login_failures_per_minute``), so guesses from elsewhere never lock the experimenter out of
  their own browser;
- a successful login clears the counts of that account from that address or browser.

Over a limit, the attempt gets a 429 page with ``Retry-After``, whether or not the password is
right.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Form, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from starlette.concurrency import run_in_threadpool

from app.console import accounts, throttle
from app.console.accounts import AccountError
from app.web import auth as guard
from app.web.auth import GUARD, Auth, get_auth
from app.web.errors import Action, message_page
from app.web.templating import page_language, templates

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


#: the login's refusal pages, rendered once per (language, kind, seconds): a login flood is
#: answered hundreds of times a second, on the event loop that also runs the live games
_REFUSALS: dict[tuple[str, str, int], bytes] = {}
_MAX_REFUSALS = 512


def _refusal(request: Request, kind: str, title: str, text: str, retry_after: int) -> Response:
    key = (page_language(request), kind, retry_after)
    body = _REFUSALS.get(key)
    if body is None:
        page = message_page(
            request,
            429,
            title,
            text,
            actions=[Action("Back to the login page", "/login", primary=True)],
            headers={"Retry-After": str(retry_after)},
        )
        body = bytes(page.body)
        if len(_REFUSALS) < _MAX_REFUSALS:
            _REFUSALS[key] = body
    return Response(
        body, 429, media_type="text/html; charset=utf-8", headers={"Retry-After": str(retry_after)}
    )


def too_many(request: Request, retry_after: int) -> Response:
    return _refusal(
        request,
        "too many",
        "Too many attempts",
        "Too many login attempts for this account or from this address within a minute. "
        "Please wait, then log in again.",
        retry_after,
    )


def busy(request: Request) -> Response:
    return _refusal(
        request,
        "busy",
        "Too many logins at once",
        "The server is checking other logins right now. Please try again in a second.",
        1,
    )


def _pre_ok(request: Request, auth: Auth, token: str) -> bool:
    return auth.csrf_ok(auth.unsign(request.cookies.get(guard.PRE_COOKIE)), token)


# -- login ---------------------------------------------------------------------------------
@router.get("/login", response_class=HTMLResponse, name="login")
async def login_page(request: Request, next: str | None = None) -> Response:
    return _form_page(request, "console/login.html", {"next": safe_next(next), "error": None})


def _keys(request: Request, email: str, device: str | None) -> list[throttle.Key]:
    """The throttle keys of one attempt, in the order they are hit (a refused key stops the
    rest being counted: an address over its limit adds nothing to an account's count)."""
    limits = get_auth(request).login_limits
    if device is not None:  # a browser that logged in to this account before
        return [throttle.Key(f"device:{device}:{email}", limits.per_account_address)]
    address = guard.client_address(request)
    return [
        throttle.Key(f"address:{address}", limits.per_address),
        throttle.Key(f"account-address:{email}:{address}", limits.per_account_address),
        throttle.Key(f"account:{email}", limits.per_account_unknown_browser),
    ]


class _Refused:
    def __init__(self, key: str, seconds: int) -> None:
        self.key = key
        self.seconds = seconds


_PRUNE_EVERY = 200  # attempts between two deletions of the counts too old to matter
_attempts_seen = 0


def _count(request: Request, keys: list[throttle.Key]) -> _Refused | None:
    """Count the attempt (committed, before any password is checked); refused or None."""
    global _attempts_seen
    with request.app.state.live.sessions.begin() as s:
        refused = throttle.hit(s, keys)
        _attempts_seen += 1
        if _attempts_seen % _PRUNE_EVERY == 0:
            throttle.prune(s)
    return None if refused is None else _Refused(*refused)


def _check(request: Request, email: str, password: str, keys: list[throttle.Key]) -> str | None:
    """Check the password (in a password check's thread): a session token, or None for a
    wrong email or password (which writes nothing)."""
    with request.app.state.live.sessions.begin() as s:
        account = accounts.authenticate(s, email=email, password=password)
        if account is None:
            return None
        # the account's own counts from here start again; the address's stay
        throttle.clear(s, [k.name for k in keys if not k.name.startswith("address:")])
        return accounts.start_session(s, account, client=guard.client_address(request))


async def _attempt(
    request: Request, auth: Auth, email: str, password: str, keys: list[throttle.Key]
) -> _Refused | str | None:
    """Count the attempt, then check the password: refused, a session token, or None."""
    refused = await run_in_threadpool(_count, request, keys)
    if refused is not None:
        return refused
    return await auth.in_checker(_check, request, email, password, keys)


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
    who = email.strip().lower()
    device = auth.device_of(request.cookies.get(guard.DEVICE_COOKIE), who)
    keys = _keys(request, who, device)
    wait = auth.refused.wait([k.name for k in keys])
    if wait is not None:  # known here to be over a limit: no database write, no check
        return too_many(request, wait)
    if not auth.start_check():
        return busy(request)
    try:
        outcome = await _attempt(request, auth, email, password, keys)
    finally:
        auth.end_check()
    if isinstance(outcome, _Refused):
        auth.refused.refuse(outcome.key, outcome.seconds)
        return too_many(request, outcome.seconds)
    if outcome is None:
        return _form_page(
            request,
            "console/login.html",
            {"next": safe_next(next), "error": "Wrong email or password.", "email": email},
            status=401,
        )
    auth.refused.forget([k.name for k in keys if not k.name.startswith("address:")])
    response = RedirectResponse(safe_next(next), status_code=303)
    guard.set_login_cookie(request, response, auth, outcome)
    guard.set_device_cookie(request, response, auth, who)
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


# -- one-time password reset links ---------------------------------------------------------
def _reset_closed(request: Request) -> Response:
    return message_page(
        request,
        404,
        "This password link is not valid",
        "It has been used, it has expired, or a newer one was made for the account. Ask an "
        "admin of the console for a new one.",
        actions=[Action("Log in", "/login", primary=True)],
    )


def _reset_valid(request: Request, token: str) -> bool:
    with request.app.state.live.sessions() as s:
        return accounts.reset_account(s, token) is not None


@router.get("/reset", response_class=HTMLResponse, name="password_reset")
async def reset_page(request: Request, token: str = "") -> Response:
    """The form of a one-time link an admin made (``/console/accounts``, ``sartrust admin
    reset``): set the account's password."""
    if not token or len(token) > 128 or not await run_in_threadpool(_reset_valid, request, token):
        return _reset_closed(request)
    return _form_page(request, "console/reset.html", {"token": token, "errors": {}})


def _use_reset(request: Request, token: str, password: str) -> None:
    with request.app.state.live.sessions.begin() as s:
        accounts.use_reset(s, token, password)


@router.post("/reset", name="password_reset_submit")
async def reset_submit(
    request: Request,
    token: Annotated[str, Form(max_length=128)] = "",
    password: Annotated[str, Form(max_length=accounts.MAX_PASSWORD)] = "",
    password2: Annotated[str, Form(max_length=accounts.MAX_PASSWORD)] = "",
    csrf_token: Annotated[str, Form(max_length=128)] = "",
) -> Response:
    """Set the password; the link is spent and the account's logins end."""
    auth = get_auth(request)
    if not _pre_ok(request, auth, csrf_token):
        raise guard.CsrfRejected
    if not await run_in_threadpool(_reset_valid, request, token):
        return _reset_closed(request)
    error = None
    if password != password2:
        error = "The two passwords differ."
    else:
        try:
            await run_in_threadpool(_use_reset, request, token, password)
        except AccountError as exc:
            error = str(exc)
    if error is not None:
        return _form_page(
            request, "console/reset.html", {"token": token, "error": error}, status=422
        )
    return RedirectResponse("/login", status_code=303)


__all__ = ["router", "safe_next"]
