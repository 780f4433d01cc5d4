"""Console watchers for ``bench/load.py --watchers K``: K experimenters on the live monitor.

The N demo trials of the load run are entered as participants of the server's default study
(rows written straight into its database: one participant per trial, in a main-phase game), so
the monitor has N live participants to show. Each watcher logs in, opens the study monitor's
event stream and the live view of one trial, and records when each update arrives. The summary
gives the gaps between updates (the monitor promises one a second, within 2 s) per stream.
"""

from __future__ import annotations

import asyncio
import itertools
import re
import secrets
import statistics
import time
from typing import Any

import httpx

from app.data.base import utcnow
from app.data.db import make_engine, session_factory
from app.data.models import Trial
from app.data.study_models import StudyParticipant, StudyTrial
from app.study.flow import Flow, PageKind
from app.study.protocol import default_protocol

_CSRF = re.compile(r'name="csrf_token" value="([^"]+)"')


def seed_participants(db_url: str, tokens: list[str]) -> str:
    """One participant of the default study per trial token, on their first main-phase game."""
    protocol = default_protocol()
    order = [c.id for c in protocol.main.conditions]
    pages = Flow(protocol, order).pages
    position = next(i for i, p in enumerate(pages) if p.kind is PageKind.TRIAL)
    engine = make_engine(db_url)
    try:
        with session_factory(engine).begin() as s:
            for i, token in enumerate(tokens):
                trial = s.query(Trial).filter(Trial.token == token).one()
                row = StudyParticipant(
                    code=secrets.token_urlsafe(16), study=protocol.name, seed=i, order_row=0,
                    condition_order=order, assignment={}, position=position, practice_started=1,
                    practice_done=1, practice_probed=0, attention_failures=0, excluded=False,
                    status="active", params={"PROLIFIC_PID": f"bench{i}"},
                    prolific_pid=f"bench{i}", completion_code="BENCH",
                    created_at=utcnow(), updated_at=utcnow(),
                )  # fmt: skip
                s.add(row)
                s.flush()
                s.add(
                    StudyTrial(
                        participant_id=row.id,
                        trial_id=trial.id,
                        phase="main",
                        position=position,
                        index=1,
                        condition=order[0],
                        strategy="baseline",
                        block=0,
                        seed=trial.seed,
                        created_at=utcnow(),
                    )
                )
    finally:
        engine.dispose()
    return protocol.name


async def _login(http: httpx.AsyncClient, email: str, password: str) -> None:
    page = await http.get("/login")
    token = _CSRF.search(page.text).group(1)  # type: ignore[union-attr]
    done = await http.post(
        "/login", data={"email": email, "password": password, "csrf_token": token}
    )
    if "/login" in str(done.url):
        raise RuntimeError("watcher login failed")


async def _stream(http: httpx.AsyncClient, path: str, arrivals: list[float], stop: asyncio.Event):
    async with http.stream("GET", path, timeout=None) as response:
        async for line in response.aiter_lines():
            if line.startswith("data: "):
                arrivals.append(time.monotonic())
            if stop.is_set():
                return


async def watcher(base: str, email: str, password: str, trial: str, stop: asyncio.Event) -> dict:
    monitor: list[float] = []
    trial_view: list[float] = []
    async with httpx.AsyncClient(base_url=base, timeout=30, follow_redirects=True) as http:
        await _login(http, email, password)
        snapshot = (await http.get("/console/api/studies/1/snapshot")).json()
        tasks = [
            asyncio.create_task(_stream(http, "/console/api/studies/1/events", monitor, stop)),
            asyncio.create_task(_stream(http, f"/console/api/trials/{trial}/events", trial_view, stop)),
        ]  # fmt: skip
        await stop.wait()
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    return {"participants": snapshot["total"], "monitor": monitor, "trial": trial_view}


def gaps(arrivals: list[float], since: float) -> list[float]:
    times = [t for t in arrivals if t >= since]
    return [b - a for a, b in itertools.pairwise(times)]


def summary(results: list[dict], since: float) -> dict[str, Any]:
    out: dict[str, Any] = {"watchers": len(results)}
    if results:
        out["participants_shown"] = results[0]["participants"]
    for key in ("monitor", "trial"):
        g = [x for r in results for x in gaps(r[key], since)]
        out[f"{key}_updates"] = len(g)
        if g:
            out[f"{key}_gap_p50_s"] = round(statistics.median(g), 3)
            out[f"{key}_gap_max_s"] = round(max(g), 3)
    return out


__all__ = ["gaps", "seed_participants", "summary", "watcher"]
