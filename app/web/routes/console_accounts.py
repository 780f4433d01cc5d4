"""The admin's part of the console: the accounts (add, remove, a one-time link to set a
password), each change logged. Only admins reach it (``require_admin``)."""

from __future__ import annotations

import secrets
from typing import Annotated, Any

from fastapi import Form, HTTPException, Request
from fastapi.responses import HTMLResponse

from app.console import accounts
from app.console import studies as records
from app.console.accounts import AccountError
from app.web.auth import AdminDep
from app.web.routes.console_base import console_router, read, render, write

router = console_router()


async def _page(
    request: Request, login: AdminDep, *, status: int = 200, **extra: Any
) -> HTMLResponse:
    listed = await read(request, accounts.list_accounts)
    base = str(request.base_url).rstrip("/")
    context = {"accounts": listed, "me": login.email, "base": base, **extra}
    return render(request, "console/accounts.html", context, status=status)


@router.get("/accounts", response_class=HTMLResponse, name="console_accounts")
async def accounts_page(request: Request, login: AdminDep) -> HTMLResponse:
    return await _page(request, login)


@router.post("/accounts", response_class=HTMLResponse, name="console_add_account")
async def add_account(
    request: Request,
    login: AdminDep,
    email: Annotated[str, Form(max_length=254)],
    admin: Annotated[str, Form(max_length=8)] = "",
) -> HTMLResponse:
    """A new account (an admin if asked) and a one-time link for it to set its password."""

    def run() -> tuple[str, str]:
        with request.app.state.live.sessions.begin() as s:
            # a password nobody knows: the account's own is set through the link
            account = accounts.add_account(
                s, email=email, password=secrets.token_urlsafe(32), admin=admin == "1"
            )
            token = accounts.new_reset(s, email=account.email, by=login.email)
            records.log_action(
                s, who=login.email, action="account added", target_kind="account",
                target=account.email[:64], study=None, reason="admin" if admin == "1" else "",
            )  # fmt: skip
            return account.email, token

    try:
        who, token = await write(request, run)
    except AccountError as exc:
        return await _page(request, login, status=422, error=str(exc))
    return await _page(request, login, link_for=who, link=f"/reset?token={token}")


@router.post("/accounts/reset", response_class=HTMLResponse, name="console_reset_account")
async def reset_account(
    request: Request, login: AdminDep, email: Annotated[str, Form(max_length=254)]
) -> HTMLResponse:
    """A one-time link (24 h) that sets the account's password; older links stop working."""

    def run() -> tuple[str, str]:
        with request.app.state.live.sessions.begin() as s:
            token = accounts.new_reset(s, email=email, by=login.email)
            who = accounts.normalise_email(email)
            records.log_action(
                s, who=login.email, action="password link made", target_kind="account",
                target=who[:64], study=None, reason="",
            )  # fmt: skip
            return who, token

    try:
        who, token = await write(request, run)
    except AccountError as exc:
        return await _page(request, login, status=422, error=str(exc))
    return await _page(request, login, link_for=who, link=f"/reset?token={token}")


@router.post("/accounts/remove", response_class=HTMLResponse, name="console_remove_account")
async def remove_account(
    request: Request, login: AdminDep, email: Annotated[str, Form(max_length=254)]
) -> HTMLResponse:
    """Remove the account: its logins end, its roles go (the actions log keeps its email)."""
    if email.strip().lower() == login.email:
        raise HTTPException(409, "an admin does not remove their own account here")

    def run() -> str:
        with request.app.state.live.sessions.begin() as s:
            gone = accounts.remove_account(s, email=email)
            records.log_action(
                s, who=login.email, action="account removed", target_kind="account",
                target=gone.email[:64], study=None, reason="",
            )  # fmt: skip
            return gone.email

    try:
        who = await write(request, run)
    except AccountError as exc:
        return await _page(request, login, status=422, error=str(exc))
    return await _page(request, login, notice=f"{who} removed")


__all__ = ["router"]
