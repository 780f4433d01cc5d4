"""The knobs of live trials that a study protocol may set (SPEC §5 fills them from a file)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

RestartPolicy = Literal["resume", "replace"]


class LiveSettings(BaseModel):
    """How live trials run. Frozen; every field has the documented default."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    time_scale: float = Field(
        1.0, gt=0, le=1000, description="game seconds per wall second (1 for participants)"
    )
    pause_limit: float = Field(
        120.0,
        gt=0,
        description="wall seconds a trial may stay paused (no connection) before it is invalid",
    )
    restart_policy: RestartPolicy = Field(
        "resume",
        description="after a server restart: 'resume' replays a running trial from its seed and "
        "logged inputs; 'replace' marks it interrupted and starts a clean replacement",
    )
    demo_enabled: bool = Field(True, description="whether /play?seed=N may start demo trials")
    demo_max_trials: int = Field(
        20, ge=0, description="demo trials that may be pending/running/paused at once"
    )
    max_queued_inputs: int = Field(
        20, ge=1, description="inputs of one trial that may wait for the next tick"
    )
    max_connections: int = Field(4, ge=1, description="open websockets per trial")
    early_input_ticks: bool = Field(
        True,
        description="a participant's input runs its trial's next tick at the clock's next slot "
        "(within ~10 ms) instead of the trial's own slot, which the trial then skips once: still "
        "one tick per period, game time never more than one tick ahead of its schedule",
    )
    checkpoint_ticks: int = Field(
        10,
        ge=1,
        description="a trial with nothing to log still records its tick this often (ticks)",
    )
    gc_tuning: bool = Field(
        True, description="keep the cyclic garbage collector's long passes out of the ticks"
    )
    gc_freeze_interval: float = Field(
        10.0, gt=0, description="seconds between moving long-lived objects out of GC passes"
    )
    switch_interval: float | None = Field(
        0.001,
        gt=0,
        description="sys.setswitchinterval for the server process (s); None keeps Python's 5 ms",
    )
    writer: Literal["process", "thread"] = Field(
        "process",
        description="where the database writes run: a child process (own core, own GIL) or "
        "a thread of the server",
    )
    wal_checkpoint_interval: float = Field(
        0.5,
        ge=0,
        description="SQLite: seconds between WAL checkpoints run by a thread of the writer "
        "process beside the commits (0: SQLite's own, inside the commit that fills the WAL)",
    )
    commit_interval: float = Field(
        0.0,
        ge=0,
        le=0.1,
        description="the least time (s) between the starts of two commits of the writer: what "
        "arrives meanwhile joins the next one, so at most 1/commit_interval commits a second "
        "(the writer's CPU is mostly per commit) for acks and ticks up to that much later; "
        "0: a commit as soon as something waits",
    )
    disk_sync_delay: float = Field(
        0.0,
        ge=0,
        le=1,
        description="benchmarks only: seconds the writer sleeps after every commit, to emulate "
        "a disk whose sync is that much slower (0 in real use)",
    )
    compute: Literal["process", "thread"] = Field(
        "process",
        description="where model fits (grounding) run: a worker process (the ticks keep the "
        "GIL) or a thread of the server",
    )
    max_inputs_per_trial: int = Field(
        5000, ge=1, description="participant inputs one trial may log (a real one has < 300)"
    )
    ended_grace: float = Field(
        600.0, ge=0, description="wall seconds an ended trial's room stays in memory"
    )


__all__ = ["LiveSettings", "RestartPolicy"]
