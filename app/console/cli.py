"""``sartrust admin add EMAIL [--password-stdin] | list | remove EMAIL``: experimenter accounts.

The password is asked twice at a prompt (not echoed), or read from the first line of standard
input with ``--password-stdin`` (for scripts); it is never taken from the command line, where
other users and the shell history would see it.
"""

from __future__ import annotations

import argparse
import getpass
import sys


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
    sub.add_parser("list", help="list the accounts")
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
                print(f"{a.email}\tcreated {a.created_at:%Y-%m-%d %H:%M}\tlast login {last}")
            if not rows:
                print("no accounts (sartrust serve prints a setup link for the first one)")
            return 0
        if args.action == "add":
            try:
                email = accounts.normalise_email(args.email)
                password = _password(args)
                with sessions.begin() as s:
                    account = accounts.add_account(s, email=email, password=password)
            except ValueError as exc:  # AccountError too
                print(f"sartrust admin add: {exc}", file=sys.stderr)
                return 2
            print(f"added {account.email}")
            return 0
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


__all__ = ["build_parser", "run"]
