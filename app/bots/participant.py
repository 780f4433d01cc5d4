"""A scripted participant that takes part in a study over the server's real pages and sockets.

`BotParticipant.run()` opens the study link, then reads each page it is sent to as a browser
would (the page's ``data-page-kind``, its form's ``action``), answers it plausibly and submits
it; on a trial page it connects to the trial's websocket (``data-ws-url``) with the live
client and plays with the engine's `ScriptedHuman`, which decides from the human view alone.
It ends on the debrief page with the completion code.

Its latent trust, which drives its commands (SPEC §3's model, through the scripted human),
comes from experience, as a participant's would (it cannot see the robots' autonomy): it starts
at 0.5 per robot and moves with every reply, up on compliance, down on a refusal (less for a
refusal that explains itself or asks for confirmation); it reports the level it ended practice
with on the 0-10 trust survey and carries it into the main phase. A `main_trust` replaces it in
the main phase (e.g. a schedule that drops mid-trial, to provoke a revolutionary period).
Ratings are drawn around 6; the preference is random.
"""

from __future__ import annotations

import asyncio
import html
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import httpx
import numpy as np

from app.constants import SEED_MAX, SeedStream

_ATTR = re.compile(r'data-([a-z-]+)="([^"]*)"')
_ACTION = re.compile(r'<form method="post" action="([^"]+)"')
_NAMES = re.compile(r'<input type="radio" name="([a-z0-9_]+)" value="(\d+)"')
_LABELS = re.compile(r'<input type="radio" name="preference" value="([^"]+)"')
_ROBOT_ITEMS = ("r1", "r2")


class BotError(Exception):
    """The server answered a bot in a way a participant could not go on from."""


@dataclass
class TrialRecord:
    phase: str
    page: str
    token: str
    outcome: dict[str, Any] | None
    commands: int
    inputs_sent: int
    repair_messages: int
    wall_seconds: float


@dataclass
class BotParticipant:
    server: str
    seed: int
    index: int = 0
    main_trust: Callable[[str, int], Any] | None = None  # (page slug, trial no.) -> TrustSpec
    practice_trials: int = 1  # how many practice trials the bot chooses to play
    theta: dict[str, float] | None = None  # the scripted human's BREM (default: its own)
    timeout: float = 600.0
    link: str = "/study"  # the study's participant link (a console-created study: /study/{slug})
    trials: list[TrialRecord] = field(default_factory=list)
    pages: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng([self.seed, self.index, int(SeedStream.BOT)])
        self.code: str | None = None
        self.completion_code: str | None = None
        self.reported: dict[str, int] = {}
        self.trust = ExperienceTrust()
        self._played: set[str] = set()

    # -- the protocol ----------------------------------------------------------------------------
    async def run(self) -> dict[str, Any]:
        pid = f"bot{self.seed}x{self.index}"
        async with httpx.AsyncClient(base_url=self.server, timeout=30.0) as http:
            r = await http.get(
                self.link,
                params={"PROLIFIC_PID": pid, "STUDY_ID": "bots", "SESSION_ID": f"s{self.index}"},
                follow_redirects=True,
            )
            deadline = time.monotonic() + self.timeout
            while True:
                if time.monotonic() > deadline:
                    raise BotError(f"bot {self.index}: timed out at {r.url}")
                if r.status_code != 200:
                    raise BotError(
                        f"bot {self.index}: HTTP {r.status_code} at {r.url}: {r.text[:300]}"
                    )
                attrs = dict(_ATTR.findall(r.text))
                path = r.url.path
                if self.code is None and path.startswith("/p/"):
                    self.code = path.split("/")[2]
                if "trial-token" in attrs:
                    attrs["study-page"] = path.rstrip("/").split("/")[-1]
                    self.pages.append(attrs["study-page"])
                    if attrs["trial-token"] in self._played:
                        await asyncio.sleep(0.05)  # the end is being committed; ask again
                    else:
                        await self._play(attrs)
                        self._played.add(attrs["trial-token"])
                    r = await http.get(html.unescape(attrs["next-url"]), follow_redirects=True)
                    continue
                kind = attrs.get("page-kind")
                if kind is None:
                    raise BotError(f"bot {self.index}: cannot read the page at {r.url}")
                self.pages.append(kind)
                if kind == "debrief":
                    self.completion_code = attrs.get("completion-code")
                    break
                form = self._answer(kind, r.text)
                action = _ACTION.search(r.text)
                if action is None:
                    raise BotError(f"bot {self.index}: no form on the {kind} page")
                r = await http.post(
                    html.unescape(action.group(1)), data=form, follow_redirects=True
                )
            summary = (await http.get(f"/api/study/participants/{self.code}")).json()
        return self._summary(summary)

    def _summary(self, server: dict[str, Any]) -> dict[str, Any]:
        per_phase: dict[str, int] = {}
        outcomes = []
        for t in server["trials"]:
            key = "practice" if t["phase"] == "practice" else t["condition"]
            per_phase[key] = per_phase.get(key, 0) + 1
            outcomes.append(
                {
                    "phase": t["phase"],
                    "condition": t["condition"],
                    "index": t["index"],
                    "seed": t["seed"],
                    "status": t["status"],
                    "success": t["success"],
                    "duration": t["duration"],
                    "commands": t["commands"],
                    "windows": t["windows"],
                }
            )
        return {
            "code": self.code,
            "completion_code": self.completion_code,
            "condition_order": server["condition_order"],
            "trials": per_phase,
            "outcomes": outcomes,
            "commands": sum(t["commands"] or 0 for t in server["trials"]),
            "repair_messages": sum(t.repair_messages for t in self.trials),
            "grounding": (server.get("grounding") or {}).get("source"),
            "status": server["status"],
        }

    # -- answers ---------------------------------------------------------------------------------
    def _rating(self, mean: float) -> str:
        return str(int(np.clip(round(self.rng.normal(mean, 1.5)), 0, 10)))

    def _answer(self, kind: str, text: str) -> dict[str, str]:
        if kind == "consent":
            return {"agree": "yes"}
        if kind in ("instructions", "condition"):
            return {}
        if kind == "practice" and 'name="r1"' in text:  # the practice trust probe
            return {r.lower(): str(round(10 * self.trust.level[r])) for r in ("R1", "R2")}
        if kind == "practice":
            done = len([t for t in self.trials if t.phase == "practice"])
            return {"choice": "another" if done < self.practice_trials else "done"}
        if kind == "trust_survey":
            self.reported = {r: round(10 * self.trust.level[r]) for r in ("R1", "R2")}
            return {r.lower(): str(v) for r, v in self.reported.items()}
        if kind == "trust_probe":
            return {r: str(self.reported.get(r.upper(), 5)) for r in _ROBOT_ITEMS}
        if kind == "preference":
            labels = _LABELS.findall(text)
            return {"preference": labels[int(self.rng.integers(len(labels)))]}
        if kind == "demographics":
            return {
                "age": str(int(self.rng.integers(18, 60))),
                "gender": "Prefer not to say",
                "gaming": "Weekly",
            }
        # any page of 0-10 ratings (fluency, NASA-TLX, attention)
        items = dict.fromkeys(name for name, _ in _NAMES.findall(text))
        if kind == "attention":
            m = re.search(r"please answer (\d+)", text)
            return {name: (m.group(1) if m else "5") for name in items}
        return {name: self._rating(6.0) for name in items}

    # -- playing ---------------------------------------------------------------------------------
    async def _play(self, attrs: dict[str, str]) -> None:
        from app.game.scripted_human import ScriptedHuman
        from app.live.client import TrialClient

        page = attrs.get("study-page", "")
        phase = "practice" if page.startswith("practice") else "main"
        started = time.monotonic()
        client = await TrialClient.connect(html.unescape(attrs["ws-url"]))
        sent = 0
        try:
            if client.ended is None:
                override = (
                    self.main_trust(page, len(self.trials))
                    if (phase == "main" and self.main_trust is not None)
                    else None
                )
                self.trust.new_trial()
                trust = override if override is not None else self.trust.spec()
                extra = {"theta": self.theta} if self.theta is not None else {}
                human = ScriptedHuman(int(self.rng.integers(SEED_MAX)), trust=trust, **extra)
                last_tick = -1
                while client.ended is None:
                    if client.closed.is_set():
                        raise BotError(
                            f"bot {self.index}: the trial socket closed ({client.close_code})"
                        )
                    if client.tick != last_tick and client.status == "running":
                        last_tick = client.tick
                        self.trust.observe(client.view.get("messages", []))
                        for inp in human.decide(client.view):
                            seq = await client.send_input(inp)
                            _ignore_refusal(client, seq)  # e.g. an input that arrives too late
                            sent += 1
                    await client.wait_for(
                        lambda c, t=last_tick: c.tick != t or c.ended is not None, timeout=30.0
                    )
            outcome = (client.ended or {}).get("outcome")
            messages = client.view.get("messages", [])
            commands = sum(1 for m in messages if m.get("sender") == "H")
            repairs = sum(1 for m in messages if m.get("type") == "repair")
        finally:
            await client.close()
        self.trials.append(
            TrialRecord(
                phase,
                page,
                attrs["trial-token"],
                outcome,
                commands,
                sent,
                repairs,
                time.monotonic() - started,
            )
        )


def _ignore_refusal(client: Any, seq: int) -> None:
    fut = getattr(client, "_waiting", {}).get(seq)
    if fut is not None:
        fut.add_done_callback(lambda f: None if f.cancelled() else f.exception())


class ExperienceTrust:
    """A bot's latent trust per robot, moved by the robots' replies."""

    STEP: ClassVar[dict[str, float]] = {"comply": 0.04, "refuse": -0.08}
    REPAIR_STEP: ClassVar[dict[str, float]] = {
        "seek_confirmation": -0.01,
        "explanation": -0.03,
        "apology": 0.02,
    }

    def __init__(self, start: float = 0.5) -> None:
        self.level = {"R1": start, "R2": start}
        self._seen = 0

    def new_trial(self) -> None:
        self._seen = 0

    def observe(self, messages: list[dict[str, Any]]) -> None:
        for m in messages[self._seen :]:
            robot = m.get("sender")
            if robot not in self.level:
                continue
            step = self.STEP.get(m.get("type", ""), 0.0)
            if m.get("type") == "repair":
                step = self.REPAIR_STEP.get(m.get("strategy") or "", 0.0)
            self.level[robot] = min(0.95, max(0.05, self.level[robot] + step))
        self._seen = len(messages)

    def spec(self) -> dict[str, Callable[[float], float]]:
        return {r: (lambda _t, r=r: self.level[r]) for r in self.level}


async def run_bots(
    n: int,
    server: str,
    *,
    seed: int = 0,
    concurrency: int | None = None,
    **kwargs: Any,
) -> list[dict[str, Any]]:
    """Run `n` bots against `server` (at most `concurrency` at once); their summaries in order."""
    limit = asyncio.Semaphore(concurrency or n)

    async def one(i: int) -> dict[str, Any]:
        async with limit:
            return await BotParticipant(server, seed, i, **kwargs).run()

    return list(await asyncio.gather(*(one(i) for i in range(n))))


__all__ = ["BotError", "BotParticipant", "run_bots"]
