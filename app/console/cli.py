"""``sartrust admin add EMAIL [--password-stdin] [--member] | list | remove EMAIL | reset EMAIL |
grant EMAIL STUDY ROLE | revoke EMAIL STUDY``: experimenter accounts and their study roles.

Accounts made here are admins (they manage accounts and see every study) unless ``--member``;
``reset`` prints a one-time link (24 h) that sets the account's password; ``grant`` gives an
account a role (owner, collaborator, viewer) in a study (its name or link slug).

The password is asked twice at a prompt (not echoed), or read from the first line of standard
input with ``--password-stdin`` (for scripts); it is never taken from the command line, where
other users and the shell history would see it.
"""

from __future__ import annotations

import argparse
import getpass
import sys
from typing import Any


def build_parser(command: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sartrust admin", description="experimenter accounts of the console"
    )
    parser.add_argument("--db", default=None, help="SQLAlchemy URL (default: the server's)")
    sub = parser.add_subparsers(dest="action", required=True)
    add = sub.add_parser("add", help="add an account (password from a prompt or stdin)")
    add.add_argument("email")
    add.add_argument(
        "--password-stdin", action="store_true", help="read the password from standard input"
    )
    add.add_argument(
        "--member", action="store_true", help="not an admin: only the studies it gets a role in"
    )
    sub.add_parser("list", help="list the accounts")
    reset = sub.add_parser("reset", help="print a one-time link that sets the password")
    reset.add_argument("email")
    reset.add_argument("--base-url", default="", help="the server's address, e.g. https://host")
    grant = sub.add_parser("grant", help="give an account a role in a study")
    grant.add_argument("email")
    grant.add_argument("study", help="the study's name or link slug")
    grant.add_argument("role", choices=["owner", "collaborator", "viewer"])
    revoke = sub.add_parser("revoke", help="take an account's role in a study away")
    revoke.add_argument("email")
    revoke.add_argument("study", help="the study's name or link slug")
    remove = sub.add_parser("remove", help="remove an account and end its logins")
    remove.add_argument("email")
    for p in sub.choices.values():
        p.add_argument("--db", default=argparse.SUPPRESS, help="SQLAlchemy URL")
    return parser


def _password(args: argparse.Namespace) -> str:
    if args.password_stdin:
        return sys.stdin.readline().rstrip("\r\n")
    first = getpass.getpass("Password: ")
    if getpass.getpass("Password again: ") != first:
        raise ValueError("the two passwords differ")
    return first


def run(args: argparse.Namespace) -> int:
    from app.console import accounts
    from app.data.db import make_engine, session_factory, upgrade
    from app.web.config import Settings

    url = args.db or Settings().database_url
    upgrade(url)
    engine = make_engine(url)
    sessions = session_factory(engine)
    try:
        if args.action == "list":
            with sessions() as s:
                rows = accounts.list_accounts(s)
            for a in rows:
                last = a.last_login_at.isoformat(timespec="seconds") if a.last_login_at else "never"
                kind = "admin" if a.is_admin else "member"
                print(
                    f"{a.email}\t{kind}\tcreated {a.created_at:%Y-%m-%d %H:%M}\tlast login {last}"
                )
            if not rows:
                print("no accounts (sartrust serve prints a setup link for the first one)")
            return 0
        if args.action == "add":
            try:
                email = accounts.normalise_email(args.email)
                password = _password(args)
                with sessions.begin() as s:
                    account = accounts.add_account(
                        s, email=email, password=password, admin=not args.member
                    )
            except ValueError as exc:  # AccountError too
                print(f"sartrust admin add: {exc}", file=sys.stderr)
                return 2
            print(f"added {account.email} ({'admin' if account.is_admin else 'member'})")
            return 0
        if args.action in ("reset", "grant", "revoke"):
            return _roles_or_reset(args, sessions)
        try:
            with sessions.begin() as s:
                account = accounts.remove_account(s, email=args.email)
        except accounts.AccountError as exc:
            print(f"sartrust admin remove: {exc}", file=sys.stderr)
            return 2
        print(f"removed {account.email} (their logins ended)")
        return 0
    finally:
        engine.dispose()


def _roles_or_reset(args: argparse.Namespace, sessions: Any) -> int:
    from app.console import accounts, roles
    from app.data.repositories import study_records

    try:
        with sessions.begin() as s:
            if args.action == "reset":
                token = accounts.new_reset(s, email=args.email, by="sartrust admin")
                print(f"one-time link (24 h): {args.base_url.rstrip('/')}/reset?token={token}")
                return 0
            study = study_records.study_by_name_or_slug(s, args.study)
            if study is None:
                raise roles.RoleError(f"no study {args.study!r}")
            if args.action == "grant":
                roles.grant(s, study_id=study.id, email=args.email, role=args.role,
                            by="sartrust admin")  # fmt: skip
                print(f"{args.email} is {args.role} of {study.name}")
            else:
                before = roles.revoke(s, study_id=study.id, email=args.email)
                print(f"{args.email} is no longer {before} of {study.name}")
    except (accounts.AccountError, roles.RoleError) as exc:
        print(f"sartrust admin {args.action}: {exc}", file=sys.stderr)
        return 2
    return 0


__all__ = ["build_parser", "run"]
