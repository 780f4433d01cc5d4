"""A synthetic participant that takes part in a study over the server's real pages and sockets.

`BotParticipant.run()` opens the study link, then reads each page it is sent to as a browser
would (the page's ``data-page-kind``, its form's ``action``), answers it and submits it; on a
trial page it connects to the trial's websocket (``data-ws-url``) with the live client and
plays. It ends on the debrief page with the completion code.

It is a `app.participants.SyntheticParticipant` (docs/participants.md): it plays from the human
view alone, its latent trust per robot moves with what it sees, and its trust survey, probes,
questionnaires and preference come from that trust and its experience. It knows the conditions
only as the blocks it plays (``b1``, ``b2``, ...: what a participant sees under neutral names).
Its latent trust per robot and window is kept per trial (`latent`) and, with ``db``, written to
the study's database (`latent_trust`) as the filter's ground truth. A `main_trust` (a trust
schedule per robot, e.g. one that drops mid-trial) replaces it in the main phase with the
engine's `ScriptedHuman` driven by that schedule.
"""

from __future__ import annotations

import asyncio
import html
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Any

import httpx
import numpy as np

from app.constants import SEED_MAX, SeedStream
from app.participants import DEFAULT_PARTICIPANTS, ParticipantSettings, SyntheticParticipant
from app.trust.events import is_command_message

if TYPE_CHECKING:
    from app.live.client import TrialClient

_ATTR = re.compile(r'data-([a-z-]+)="([^"]*)"')
_ACTION = re.compile(r'<form method="post" action="([^"]+)"')
_NAMES = re.compile(r'<input type="radio" name="([a-z0-9_]+)" value="(\d+)"')
_LABELS = re.compile(r'<input type="radio" name="preference" value="([^"]+)"')
_ROBOT_ITEMS = ("r1", "r2")


#: what a bot can be told to do (`sartrust bots --behaviour NAME=N`)
BEHAVIOURS = ("complete", "withdraw", "drop_out", "fail_attention", "switch_tabs", "phone",
              "idle")  # fmt: skip
#: the device a bot reports on the admission check: a laptop; a phone bot a touch-only phone
LAPTOP = {"adm_fine_pointer": "1", "adm_hover": "1", "adm_touch_points": "0",
          "adm_width": "1280", "adm_height": "720"}  # fmt: skip
PHONE = {"adm_fine_pointer": "0", "adm_hover": "0", "adm_touch_points": "5",
         "adm_width": "390", "adm_height": "844"}  # fmt: skip
#: what a switch_tabs bot reports on every game page: 2 s hidden, one blur
SWITCH_TABS = [
    {"kind": "blur", "t": 900.0},
    {"kind": "hidden", "t": 1000.0},
    {"kind": "visible", "t": 3000.0},
    {"kind": "focus", "t": 3010.0},
]


def _nothing(view: dict[str, Any]) -> list[Any]:
    """An idle participant's inputs: none (it answers no attention question either)."""
    return []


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


@dataclass(frozen=True)
class _Item:
    """A rating item as the page shows it (its radio buttons' name and range)."""

    id: str
    min: int
    max: int


@dataclass
class BotParticipant:
    server: str
    seed: int
    index: int = 0
    main_trust: Callable[[str, int], Any] | None = None  # (page slug, trial no.) -> TrustSpec
    practice_trials: int | None = None  # how many practice trials it plays (None: its own choice)
    theta: dict[str, float] | None = None  # the ScriptedHuman's BREM under `main_trust`
    participants: ParticipantSettings | None = None  # the synthetic participant's settings
    window: float = 10.0  # s: the latent-trust windows (the protocol's trust.window)
    timeout: float = 600.0
    link: str = "/study"  # the study's participant link (a console-created study: /study/{slug})
    #: how the participation goes (BEHAVIOURS): complete; withdraw or drop_out on reaching the
    #: trust survey after practice; fail_attention (every attention check answered wrongly)
    behaviour: str = "complete"
    return_after: float | None = None  # drop_out: seconds until it opens its link again
    trials: list[TrialRecord] = field(default_factory=list)
    pages: list[str] = field(default_factory=list)
    #: (trial token, latent-trust rows per robot and window) of every trial played
    latent: list[tuple[str, list[dict[str, Any]]]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng([self.seed, self.index, int(SeedStream.BOT)])
        self.code: str | None = None
        self.completion_code: str | None = None
        self.outcome: str | None = None
        self.left = False  # dropped out for good (never came back)
        self._acted = False
        if self.behaviour not in BEHAVIOURS:
            raise ValueError(f"unknown behaviour {self.behaviour!r}: one of {BEHAVIOURS}")
        person_rng = np.random.default_rng([self.seed, self.index, int(SeedStream.BOT_PERSON)])
        person_seed = int(person_rng.integers(SEED_MAX))
        self.person = SyntheticParticipant(person_seed, self.participants or DEFAULT_PARTICIPANTS)
        self._played: set[str] = set()
        self._blocks: list[str] = []  # the main-phase blocks in the order played

    # -- the protocol ----------------------------------------------------------------------------
    async def run(self) -> dict[str, Any]:
        pid = f"bot{self.seed}x{self.index}"
        async with httpx.AsyncClient(base_url=self.server, timeout=30.0) as http:
            r = await _patient(
                http,
                "GET",
                self.link,
                params={"PROLIFIC_PID": pid, "STUDY_ID": "bots", "SESSION_ID": f"s{self.index}"},
                follow_redirects=True,
            )
            deadline = time.monotonic() + self.timeout
            while True:
                if time.monotonic() > deadline:
                    raise BotError(f"bot {self.index}: timed out at {r.url}")
                ended = r.status_code in (403, 410) and 'data-page-kind="outcome"' in r.text
                if r.status_code != 200 and not ended:  # a refusal's page is an outcome too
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
                        # an "ended" sent on connecting can come before the end's commit
                        # (a broadcast one never does) and no message follows that commit:
                        # ask for the page again
                        await asyncio.sleep(0.05)
                    else:
                        if self.behaviour == "switch_tabs":  # away from the game for a while
                            await _patient(
                                http, "POST", f"/p/{self.code}/interactions",
                                json={"events": SWITCH_TABS},
                            )  # fmt: skip
                        await self._play(attrs)
                        self._played.add(attrs["trial-token"])
                    r = await _patient(
                        http, "GET", html.unescape(attrs["next-url"]), follow_redirects=True
                    )
                    continue
                kind = attrs.get("page-kind")
                if kind is None:
                    raise BotError(f"bot {self.index}: cannot read the page at {r.url}")
                self.pages.append(kind)
                if kind in ("debrief", "outcome"):
                    self.completion_code = attrs.get("completion-code")
                    self.outcome = attrs.get("outcome")
                    break
                if (
                    kind == "trust_survey"
                    and self.behaviour in ("withdraw", "drop_out")
                    and not self._acted
                ):
                    self._acted = True
                    if self.behaviour == "withdraw":
                        r = await _patient(
                            http, "POST", f"/p/{self.code}/withdraw", data={"confirm": "yes"}
                        )
                        continue
                    if self.return_after is None:
                        self.left = True
                        break
                    await asyncio.sleep(self.return_after)
                    # back: it goes on if it still may
                    r = await _patient(http, "GET", f"/p/{self.code}", follow_redirects=True)
                    continue
                if kind == "admission":  # the device check: it measures its round trip
                    form = await self._device(http)
                else:
                    form = self._answer(kind, r.text, path.rstrip("/").split("/")[-1])
                action = _ACTION.search(r.text)
                if action is None:
                    raise BotError(f"bot {self.index}: no form on the {kind} page")
                r = await _patient(
                    http, "POST", html.unescape(action.group(1)), data=form, follow_redirects=True
                )
            if self.code is None:  # turned away before consent: a visitor, not a participant
                return self._summary(
                    {"trials": [], "condition_order": [], "status": None, "outcome": self.outcome}
                )
            found = await http.get(f"/api/study/participants/{self.code}")
            if found.status_code == 403:  # still taking part (it left without an end)
                return self._summary({"trials": [], "condition_order": [], "status": "active"})
            summary = found.json()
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
            "behaviour": self.behaviour,
            "outcome": server.get("outcome", self.outcome),
        }

    # -- answers ---------------------------------------------------------------------------------
    async def _device(self, http: httpx.AsyncClient) -> dict[str, str]:
        """The admission check's report: a laptop (a phone bot: a phone), with the median of
        five timed requests to the server as its round trip, as the check page measures it."""
        samples = []
        for _ in range(5):
            started = time.monotonic()
            await http.get("/api/health")
            samples.append((time.monotonic() - started) * 1000.0)
        rtt = sorted(samples)[len(samples) // 2]
        device = PHONE if self.behaviour == "phone" else LAPTOP
        return {"step": "check", **device, "adm_rtt": str(round(rtt))}

    @staticmethod
    def _items(text: str) -> list[_Item]:
        values: dict[str, list[int]] = {}
        for name, value in _NAMES.findall(text):
            values.setdefault(name, []).append(int(value))
        return [_Item(name, min(v), max(v)) for name, v in values.items()]

    def _ratings(self, text: str) -> dict[str, str]:
        items = {i.id: i for i in self._items(text)}
        lo = min((i.min for i in items.values()), default=0)
        hi = max((i.max for i in items.values()), default=10)
        return {r.lower(): str(v) for r, v in self.person.trust_ratings(lo, hi).items()}

    def _answer(self, kind: str, text: str, slug: str) -> dict[str, str]:
        if kind == "consent":  # with the device report the consent page carries
            hidden = dict(
                re.findall(r'<input type="hidden" name="(adm_[a-z_]+)" value="([^"]*)"', text)
            )
            return {"agree": "yes", **hidden}
        if kind in ("instructions", "condition"):
            return {}
        if kind == "practice" and 'name="r1"' in text:  # the practice trust probe
            return self._ratings(text)
        if kind == "practice":
            done = len([t for t in self.trials if t.phase == "practice"])
            if self.practice_trials is not None:
                return {"choice": "another" if done < self.practice_trials else "done"}
            return {"choice": self.person.practice_choice(done)}
        if kind in ("trust_survey", "trust_probe"):
            return self._ratings(text)
        if kind == "preference":
            # in the order the blocks were played, as the form sends them (unescaped)
            labels = [html.unescape(v) for v in _LABELS.findall(text)]
            blocks = self._blocks[: len(labels)] or [f"b{i + 1}" for i in range(len(labels))]
            choice = self.person.preference(blocks)
            return {"preference": labels[blocks.index(choice)]}
        if kind == "demographics":
            return {
                "age": str(self.person.demographics()["age"]),
                "gender": "Prefer not to say",
                "gaming": "Weekly",
            }
        if kind == "attention":
            # the number the question asks for, read as a person would, in any language
            legend = re.search(r"<legend>([^<]*)</legend>", text)
            m = re.search(r"\d+", legend.group(1)) if legend else None
            items = dict.fromkeys(name for name, _ in _NAMES.findall(text))
            right = m.group(0) if m else "5"
            if self.behaviour == "fail_attention":  # any other value on the scale
                right = "0" if right != "0" else "1"
            return {name: right for name in items}
        block = _block(slug)
        if kind == "nasa_tlx":
            return {k: str(v) for k, v in self.person.workload(self._items(text), block).items()}
        # fluency, or any other page of ratings about the condition just played
        return {k: str(v) for k, v in self.person.questionnaire(self._items(text), block).items()}

    # -- playing ---------------------------------------------------------------------------------
    async def _play(self, attrs: dict[str, str]) -> None:
        from app.game.inputs import Input
        from app.game.scripted_human import ScriptedHuman
        from app.live.client import TrialClient, resolve_ws_url

        page = attrs.get("study-page", "")
        phase = "practice" if page.startswith("practice") else "main"
        block = _block(page) if phase == "main" else None
        if block is not None and block not in self._blocks:
            self._blocks.append(block)
        started = time.monotonic()
        client = await TrialClient.connect(
            resolve_ws_url(html.unescape(attrs["ws-url"]), self.server)
        )
        sent = 0
        player = None
        try:
            if client.ended is None:
                override = (
                    self.main_trust(page, len(self.trials))
                    if (phase == "main" and self.main_trust is not None)
                    else None
                )
                decide: Callable[[dict[str, Any]], list[Input]]
                if override is not None:
                    seed = int(self.rng.integers(SEED_MAX))
                    if self.theta is not None:
                        human = ScriptedHuman(seed, self.theta, trust=override)
                    else:
                        human = ScriptedHuman(seed, trust=override)
                    decide = human.decide
                else:
                    player = self.person.start_trial(block)
                    decide = player.decide
                if self.behaviour == "idle":  # connected, but it never does anything
                    decide = _nothing
                last_tick = -1
                while client.ended is None:
                    if client.closed.is_set():
                        raise BotError(
                            f"bot {self.index}: the trial socket closed ({client.close_code})"
                        )
                    if client.tick != last_tick and client.status == "running":
                        last_tick = client.tick
                        for inp in decide(client.view):
                            seq = await client.send_input(inp)
                            _ignore_refusal(client, seq)  # e.g. an input that arrives too late
                            sent += 1
                    await client.wait_for(partial(_moved, since=last_tick), timeout=30.0)
            outcome = (client.ended or {}).get("outcome")
            messages = client.view.get("messages", [])
            commands = sum(1 for m in messages if is_command_message(m))
            repairs = sum(1 for m in messages if m.get("type") == "repair")
            if player is not None:
                final = dict(client.view)
                final["outcome"] = final.get("outcome") or outcome
                if final["outcome"] is not None:
                    final["tick"] = max(int(final["tick"]), last_tick + 1)
                    player.decide(final)  # it sees how the trial ended
                self.person.end_trial(player)
                self.latent.append((attrs["trial-token"], player.trust_windows(self.window)))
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


def _block(slug: str) -> str:
    """The block of a main-phase page slug (``trial-b2-t3`` -> ``b2``)."""
    m = re.search(r"-(b\d+)", slug)
    return m.group(1) if m else "b1"


async def _patient(http: httpx.AsyncClient, method: str, url: str, **kw: Any) -> httpx.Response:
    """A request that, like a person, waits and tries again when the server says 429 (too many
    requests from this address: all bots share one) or 503 (busy), up to 60 times. Like a
    browser, it also sends a request again when a kept-alive connection was closed before any
    answer came (the server timed it out just as it was reused: nothing was read)."""
    for _ in range(60):
        try:
            r = await http.request(method, url, **kw)
        except httpx.RemoteProtocolError:
            await asyncio.sleep(0.2)
            continue
        if r.status_code not in (429, 503):
            return r
        if r.history:  # the request itself went through; a redirect's page was refused
            method, url = "GET", str(r.url)
            kw = {"follow_redirects": True}
        try:
            wait = float(r.headers.get("retry-after", "1"))
        except ValueError:
            wait = 1.0
        await asyncio.sleep(min(max(wait, 0.2), 5.0))
    return await http.request(method, url, **kw)


def _moved(client: TrialClient, *, since: int) -> bool:
    """The trial went past tick ``since``, or ended."""
    return client.tick != since or client.ended is not None


def _ignore_refusal(client: Any, seq: int) -> None:
    fut = getattr(client, "_waiting", {}).get(seq)
    if fut is not None:
        fut.add_done_callback(lambda f: None if f.cancelled() else f.exception())


async def run_bots(
    n: int,
    server: str,
    *,
    seed: int = 0,
    concurrency: int | None = None,
    db: str | None = None,
    behaviours: list[str] | None = None,
    **kwargs: Any,
) -> list[dict[str, Any]]:
    """Run `n` bots against `server` (at most `concurrency` at once); their summaries in order.

    With `db` (the server's database URL) each bot's latent trust is written to `latent_trust`
    once it has finished. `behaviours` gives each bot's behaviour (by index; default complete).
    """
    limit = asyncio.Semaphore(concurrency or n)

    async def one(i: int) -> dict[str, Any]:
        async with limit:
            kind = behaviours[i] if behaviours and i < len(behaviours) else "complete"
            bot = BotParticipant(server, seed, i, behaviour=kind, **kwargs)
            summary = await bot.run()
            if db is not None:
                summary["latent_rows"] = await asyncio.to_thread(write_latent, db, bot)
            return summary

    return list(await asyncio.gather(*(one(i) for i in range(n))))


def write_latent(db: str, bot: BotParticipant) -> int:
    """Store `bot`'s latent trust in the database at `db` (by trial token); rows written."""
    from app.data.db import make_engine, session_factory
    from app.data.repositories.simulation import add_latent_trust
    from app.data.repositories.trials import trial_by_token

    engine = make_engine(db)
    n = 0
    try:
        with session_factory(engine).begin() as s:
            for token, rows in bot.latent:
                trial = trial_by_token(s, token)
                if trial is None:
                    raise BotError(f"bot {bot.index}: trial {token} is not in {db}")
                data = {"model": "app.participants", "seed": bot.person.seed, "bot": bot.index}
                n += add_latent_trust(s, trial.id, rows, source=data)
    finally:
        engine.dispose()
    return n


__all__ = ["BEHAVIOURS", "BotError", "BotParticipant", "run_bots", "write_latent"]
