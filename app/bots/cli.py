"""``sartrust bots N --server URL [--seed S] [--db URL]``: N synthetic participants through a
running study (app.participants; docs/participants.md).

Prints a JSON list with one summary per participant: ``code``, ``condition_order`` (condition
ids in the order played), ``trials`` (trials played per phase: ``practice`` and each condition),
``outcomes`` (per trial: phase, condition, status, success, duration, commands, windows),
``commands`` (total), ``repair_messages``, ``grounding`` (fit | theta_pop), ``completion_code``,
``behaviour`` and ``outcome`` (how the participation ended: completed, withdrawn, ...; null for
one that left and has not come back), and with ``--db`` ``latent_rows`` (latent-trust rows written to the server's database).
Start the server with a high ``--time-scale`` for speed.
"""

from __future__ import annotations

import argparse
import json
import sys


def build_parser(command: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=f"sartrust {command}",
        description="drive scripted participants through a running study server",
    )
    parser.add_argument("n", type=int, help="number of participants")
    parser.add_argument("--server", required=True, help="base URL, e.g. http://127.0.0.1:8000")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bots' choices")
    parser.add_argument(
        "--concurrency", type=int, default=None, help="participants at once (default all)"
    )
    parser.add_argument(
        "--practice-trials",
        type=int,
        default=None,
        help="practice trials each bot plays (default: each synthetic participant's own choice)",
    )
    parser.add_argument(
        "--db",
        default=None,
        help="the server's database URL: store each bot's latent trust there (latent_trust)",
    )
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds per participant")
    parser.add_argument(
        "--link", default="/study", help="the study's link path (default /study, the default study)"
    )
    parser.add_argument(
        "--behaviour",
        action="append",
        default=[],
        metavar="NAME=N",
        help="N of the bots (the first ones) do NAME instead of completing: withdraw or "
        "drop_out (on reaching the trust survey after practice), fail_attention (answer every "
        "attention check wrongly), switch_tabs (report the tab hidden 2 s and one blur on every game "
        "page), phone (report a touch-only phone on the admission check: screened out), idle "
        "(connected to every game but never acting nor answering its attention question); "
        "repeat for several",
    )
    parser.add_argument(
        "--return-after",
        type=float,
        default=None,
        help="seconds after which a drop_out bot opens its link again (default: never)",
    )
    return parser


def behaviours(specs: list[str], n: int) -> list[str]:
    """Each bot's behaviour from ``NAME=N`` specs (in order; the rest complete)."""
    from app.bots.participant import BEHAVIOURS

    out: list[str] = []
    for spec in specs:
        name, _, count = spec.partition("=")
        if name not in BEHAVIOURS or not (count or "1").isdigit():
            raise ValueError(f"--behaviour {spec!r}: NAME=N with NAME one of {BEHAVIOURS}")
        out += [name] * int(count or "1")
    if len(out) > n:
        raise ValueError(f"--behaviour asks for {len(out)} bots, only {n} run")
    return out + ["complete"] * (n - len(out))


def run(args: argparse.Namespace) -> int:
    import asyncio

    from app.bots.participant import BotError, run_bots

    if args.n < 1:
        print("sartrust bots: N must be at least 1", file=sys.stderr)
        return 2
    try:
        kinds = behaviours(args.behaviour, args.n)
    except ValueError as exc:
        print(f"sartrust bots: {exc}", file=sys.stderr)
        return 2
    try:
        summaries = asyncio.run(
            run_bots(
                args.n,
                args.server.rstrip("/"),
                seed=args.seed,
                concurrency=args.concurrency,
                practice_trials=args.practice_trials,
                timeout=args.timeout,
                link=args.link,
                db=args.db,
                behaviours=kinds,
                return_after=args.return_after,
            )
        )
    except (BotError, OSError) as exc:
        print(f"sartrust bots: {exc}", file=sys.stderr)
        return 1
    json.dump(summaries, sys.stdout, indent=2)
    print()
    return 0


__all__ = ["build_parser", "run"]
