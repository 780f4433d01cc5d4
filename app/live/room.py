"""A trial room: one running trial, its engine, its queued inputs and its open connections.

Handlers only enqueue (:meth:`TrialRoom.handle_text`); the tick clock calls :meth:`TrialRoom.step`,
which applies the queued inputs, adds the tick's rows to the clock's shared write set, and
registers what to send once that write set is committed: the acks, then the tick message. So
nothing a participant sees or is told is lost by a crash: a participant only ever sees
committed ticks.

Everything here runs on the event loop; the room is never touched from another thread.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import TYPE_CHECKING, Any

import orjson

from app.data.models import (
    TRANSITIONS,
    AutonomyChange,
    GameEventRow,
    OutcomeRow,
    RelationalEventRow,
    Trial,
    TrialInput,
    TrialStatus,
    TrialTransition,
    TrustWindow,
    utcnow,
)
from app.game.inputs import CONTROL_INPUTS, Input, InputError, SetAutonomy, SetRepair, parse_input
from app.live import protocol as p
from app.live.controller import NullController, TrialContext, TrialController
from app.live.metrics import LiveMetrics
from app.live.settings import LiveSettings
from app.live.writer import WriteSet
from app.trust.events import is_command

if TYPE_CHECKING:
    from starlette.websockets import WebSocket

    from app.game.engine import Game
    from app.game.types import StepResult

log = logging.getLogger(__name__)

_OPTS = orjson.OPT_NON_STR_KEYS  # int keys become strings, as with json


def _dumps(obj: Any) -> str:
    """Compact JSON text (orjson: ~15x the stdlib's speed on a tick message; same values).

    What orjson cannot encode (an integer past 64 bits, logged by an earlier version that let
    one in) falls back to the stdlib, so no stored value can stop a trial's messages.
    """
    try:
        return orjson.dumps(obj, option=_OPTS).decode()
    except TypeError:
        return json.dumps(obj, separators=(",", ":"), default=str)


MESSAGES = "messages"
_ABSENT = object()

#: close codes
CLOSE_UNKNOWN = 4404
CLOSE_TRIAL_CLOSED = 4410
CLOSE_TOO_MANY = 4429
CLOSE_BACKLOG = 4408
CLOSE_SERVER_ERROR = 1011
CLOSE_GOING_AWAY = 1001


class IllegalTransition(RuntimeError):
    pass


class Connection:
    """One open websocket of a room, with an outbox drained by its own sender task."""

    MAX_BACKLOG = 4096  # messages; a 10 Hz trial sends ~10 a second

    def __init__(self, websocket: WebSocket, metrics: LiveMetrics) -> None:
        self.websocket = websocket
        self.metrics = metrics
        self._outbox: asyncio.Queue[tuple[str | None, float | None]] = asyncio.Queue()
        self.closed = False
        self.close_code: int | None = None

    def send(self, text: str, tick_start: float | None = None) -> None:
        """Queue ``text``; ``tick_start`` (loop time) marks an ack whose latency is measured."""
        if self.closed:
            return
        if self._outbox.qsize() >= self.MAX_BACKLOG:
            # a client that does not read: drop it; it reconnects and gets a fresh state
            self.close(CLOSE_BACKLOG)
            return
        self._outbox.put_nowait((text, tick_start))

    def close(self, code: int = 1000) -> None:
        if not self.closed:
            self.closed = True
            self.close_code = code
            self._outbox.put_nowait((None, None))

    async def run_sender(self) -> None:
        ws = self.websocket
        try:
            while True:
                text, tick_start = await self._outbox.get()
                if text is None:
                    break
                await ws.send_text(text)
                if tick_start is not None:
                    self.metrics.ack_latency.add(time.monotonic() - tick_start)
        except Exception:
            self.closed = True
            return
        with contextlib.suppress(Exception):
            await ws.close(self.close_code or 1000)


@dataclass(slots=True)
class Pending:
    seq: int | None  # None for controller inputs
    input: Input
    received_at: datetime

    @property
    def source(self) -> str:
        return "participant" if self.seq is not None else "controller"


class TrialRoom:
    """One trial in memory. Created by :class:`app.live.manager.LiveManager`."""

    def __init__(
        self,
        *,
        trial_id: int,
        token: str,
        kind: str,
        game: Game,
        status: TrialStatus,
        live: LiveSettings,
        metrics: LiveMetrics,
        submit: Callable[[WriteSet], None],
        on_status: Callable[[TrialRoom, TrialStatus, TrialStatus], None],
        controller: TrialController | None = None,
        controller_config: dict[str, Any] | None = None,
        loop_time: Callable[[], float],
        rebuild: Callable[[], tuple[Game, TrialController]] | None = None,
    ) -> None:
        self.trial_id = trial_id
        self.token = token
        self.kind = kind
        self.game = game
        self.status = status
        self.live = live
        self.metrics = metrics
        self._submit = submit
        self._on_status = on_status
        self._loop_time = loop_time
        #: a fresh game and controller for this trial (to run a failed tick again without its
        #: inputs); None: a failed tick stops the trial
        self._rebuild = rebuild
        #: (tick, inputs) of every tick that applied inputs, to rebuild the game in memory
        self.applied: list[tuple[int, list[Input]]] = []
        self.controller: TrialController = controller or NullController()
        self.controller_config = controller_config or {}
        self.ctx = TrialContext(self)
        self.connections: list[Connection] = []
        self.pending: list[Pending] = []
        self.acks: dict[int, p.AckMessage] = {}  # committed inputs, by seq
        self.queued_seqs: set[int] = set()
        self.last_seq = 0
        self.n_commands = 0
        self.started = False
        self.failed = False
        #: loop time since which nobody is connected (pending or paused), else None
        self.idle_since: float | None = loop_time()
        self.ended_at: float | None = None
        self.outcome: dict[str, Any] | None = None
        self._windows: list[dict[str, Any]] = []
        self._paused_seconds = 0.0
        self._msg_cache: tuple[int, str, Any] = (0, "[]", None)
        self._last_checkpoint = game.tick
        self._view_version, view, _ = game.human_view_patch(None)
        self.view = view  # after the last step
        self.committed_view = view  # after the last committed step
        self.committed_tick = game.tick
        self.committed_time = game.time

    # -- connections -----------------------------------------------------------------------
    @property
    def tick_rate(self) -> float:
        return float(self.game.settings.tick_rate)

    def state_message(self) -> str:
        return p.dump(
            p.StateMessage(
                tick=self.committed_tick,
                time=self.committed_time,
                time_scale=self.live.time_scale,
                tick_rate=self.tick_rate,
                view=self.committed_view,
                status=str(self.status),
                last_seq=self.last_seq,
            )
        )

    def ended_message(self) -> str:
        return p.dump(
            p.EndedMessage(
                tick=self.committed_tick,
                time=self.committed_time,
                status=str(self.status),
                outcome=self.outcome,
            )
        )

    def attach(self, conn: Connection) -> bool:
        """Add a connection: send it the state; resume the trial if it was paused/pending."""
        if len(self.connections) >= self.live.max_connections:
            conn.send(
                p.dump(
                    p.ErrorMessage(
                        code=p.RATE_LIMITED,
                        message=f"at most {self.live.max_connections} connections per trial",
                    )
                )
            )
            conn.close(CLOSE_TOO_MANY)
            return False
        if self.status in (TrialStatus.PENDING, TrialStatus.PAUSED):
            reason = "connected" if self.status is TrialStatus.PENDING else "reconnected"
            self.transition(TrialStatus.RUNNING, reason)
            self.broadcast(
                p.dump(p.ResumedMessage(tick=self.committed_tick, time=self.committed_time))
            )
        self.connections.append(conn)
        conn.send(self.state_message())
        if self.status is TrialStatus.ENDED:
            conn.send(self.ended_message())
        return True

    def detach(self, conn: Connection) -> None:
        if conn in self.connections:
            self.connections.remove(conn)
        conn.close()
        if not self.connections and self.status is TrialStatus.RUNNING:
            self.transition(TrialStatus.PAUSED, "disconnected")

    def broadcast(self, text: str, tick_start: float | None = None) -> None:
        for conn in self.connections:
            conn.send(text, tick_start)

    def close_all(self, code: int) -> None:
        for conn in list(self.connections):
            conn.close(code)
        self.connections.clear()

    # -- status ------------------------------------------------------------------------------
    def transition(
        self, new: TrialStatus, reason: str | None = None, batch: WriteSet | None = None
    ) -> None:
        """Move to ``new`` (checked against :data:`TRANSITIONS`) and log it durably."""
        old = self.status
        if new not in TRANSITIONS[old]:
            raise IllegalTransition(f"trial {self.trial_id}: {old} -> {new} is not allowed")
        self.status = new
        now = self._loop_time()
        ws = batch if batch is not None else WriteSet()
        values: dict[str, Any] = {
            "status": str(new),
            "status_reason": reason,
            "tick": self.game.tick,
            "time": self.game.time,
        }
        if new is TrialStatus.RUNNING:
            if self.idle_since is not None and old is TrialStatus.PAUSED:
                values["paused_seconds"] = self._paused_total(now)
            self.idle_since = None
            if not self.started:
                values["started_at"] = utcnow()
        elif new in (TrialStatus.PAUSED,):
            self.idle_since = now
        elif new in (TrialStatus.ENDED, TrialStatus.INVALID, TrialStatus.INTERRUPTED):
            values["ended_at"] = utcnow()
            self.ended_at = now
        ws.update(Trial, self.trial_id, **values)
        ws.insert(
            TrialTransition,
            {
                "trial_id": self.trial_id,
                "tick": self.game.tick,
                "from_status": str(old),
                "to_status": str(new),
                "reason": reason,
                "at": utcnow(),
            },
        )
        if batch is None:
            self._submit(ws)
        if new is TrialStatus.RUNNING and not self.started:
            self.started = True
            self.controller.on_start(self.ctx)
        self._on_status(self, old, new)

    def _paused_total(self, now: float) -> float:
        if self.idle_since is not None:
            self._paused_seconds += now - self.idle_since
        return self._paused_seconds

    # -- inputs ------------------------------------------------------------------------------
    def handle_text(self, conn: Connection, text: str | bytes) -> None:
        """A client message: answer errors and pings at once; queue inputs for the next tick."""
        try:
            msg = p.parse_client_message(text)
            if isinstance(msg, p.PingMessage):
                conn.send(p.dump(p.PongMessage()))
                return
            self._enqueue_participant(conn, msg)
        except p.ProtocolError as err:
            conn.send(p.dump(err.to_message()))
        except Exception:  # a server bug on one message: refuse it, keep the trial and socket
            log.exception("trial %s: a client message could not be handled", self.trial_id)
            conn.send(
                p.dump(
                    p.ErrorMessage(
                        code=p.SERVER_ERROR, message="the server could not handle this message"
                    )
                )
            )

    def _enqueue_participant(self, conn: Connection, msg: p.InputMessage) -> None:
        seq = msg.seq
        if seq in self.acks:  # a resend of an applied input: same answer, nothing applied
            conn.send(p.dump(self.acks[seq]))
            return
        if seq in self.queued_seqs:  # already waiting; its ack will come
            return
        if self.status is not TrialStatus.RUNNING:
            raise p.ProtocolError(p.OUT_OF_PLACE, f"the trial is {self.status}", seq)
        if seq <= self.last_seq:
            raise p.ProtocolError(
                p.DUPLICATE_SEQ, f"seq {seq} is not above the last seq {self.last_seq}", seq
            )
        try:
            inp = parse_input(p.parse_participant_input(msg.input, seq))
        except InputError as exc:
            raise p.ProtocolError(p.BAD_INPUT, str(exc), seq) from None
        if isinstance(inp, CONTROL_INPUTS):
            raise p.ProtocolError(
                p.FORBIDDEN_INPUT, f"{inp.kind!r} is not a participant input", seq
            )
        if len(self.acks) + len(self.queued_seqs) >= self.live.max_inputs_per_trial:
            raise p.ProtocolError(
                p.RATE_LIMITED,
                f"this trial has {self.live.max_inputs_per_trial} inputs already",
                seq,
            )
        if len(self.pending) >= self.live.max_queued_inputs:
            raise p.ProtocolError(
                p.RATE_LIMITED, f"more than {self.live.max_queued_inputs} inputs waiting", seq
            )
        self.last_seq = seq
        self.queued_seqs.add(seq)
        self.pending.append(Pending(seq, inp, utcnow()))

    def enqueue_control(self, control: SetAutonomy | SetRepair) -> None:
        """A controller's input, applied at the next tick like any other."""
        self.pending.append(Pending(None, control, utcnow()))

    def record_window(self, **row: Any) -> None:
        self._windows.append(row)

    def replayed(self) -> None:
        """The game was replayed to the last committed tick: that is what participants see."""
        view = self.game.human_view()
        self.view = self.committed_view = view
        self.committed_tick, self.committed_time = self.game.tick, self.game.time
        self._last_checkpoint = self.game.tick

    # -- the tick ----------------------------------------------------------------------------
    def step(self, batch: WriteSet, tick_start: float) -> None:
        """Apply the queued inputs, step the engine once, stage rows and post-commit sends.

        A tick that fails (the engine, the controller or the encoding raised) stages nothing:
        the game and controller are rebuilt in memory to the previous tick and the tick runs
        again without the participant's inputs (then without any), which are logged and acked
        as not applied. Only a tick that fails with no input at all stops the trial.
        """
        pending, self.pending = self.pending, []
        saved = self._save()
        try:
            local = self._step(pending, [], tick_start)
        except Exception as exc:
            if self._rebuild is None:
                raise
            log.exception(
                "trial %s: tick %s failed with %d input(s); running it again without them",
                self.trial_id,
                saved[0] + 1,
                len(pending),
            )
            local = self._step_again(pending, saved, tick_start, exc)
        batch.merge(local)

    def _save(self) -> tuple[Any, ...]:
        return (
            self.game.tick,
            self.n_commands,
            list(self._windows),
            self._msg_cache,
            self._view_version,
            self.view,
            self._last_checkpoint,
            self.outcome,
            self.status,
        )

    def _step_again(
        self, pending: list[Pending], saved: tuple[Any, ...], tick_start: float, exc: Exception
    ) -> WriteSet:
        controls = [q for q in pending if q.seq is None]
        tries = [(controls, [q for q in pending if q.seq is not None]), ([], pending)]
        for i, (keep, drop) in enumerate(tries):
            if i and not drop:
                break
            self._restore(saved)
            try:
                return self._step(keep, drop, tick_start, reason=type(exc).__name__, full=True)
            except Exception as again:
                exc = again
        raise exc

    def _restore(self, saved: tuple[Any, ...]) -> None:
        """The room as it was before the failed tick, its game and controller rebuilt."""
        (tick, self.n_commands, windows, self._msg_cache, self._view_version, self.view,
         self._last_checkpoint, self.outcome, self.status) = saved  # fmt: skip
        self._windows = windows
        self.pending = []
        assert self._rebuild is not None
        game, controller = self._rebuild()
        self.game, self.controller = game, controller
        self.ctx = ctx = TrialContext(self)
        by_tick = dict(self.applied)
        ctx.replaying = ctx._drop_controls = True  # their controls are logged or pending already
        try:
            if self.started:
                controller.on_start(ctx)
            while game.tick < tick:
                controller.on_step(ctx, game.step(by_tick.get(game.tick + 1, [])))
        finally:
            ctx.replaying = ctx._drop_controls = False
        self._view_version, self.view, _ = game.human_view_patch(None)

    def _step(
        self,
        pending: list[Pending],
        not_applied: list[Pending],
        tick_start: float,
        *,
        reason: str = "",
        full: bool = False,
    ) -> WriteSet:
        """One tick applying ``pending``, its rows and sends in a write set of its own."""
        batch = WriteSet()
        result = self.game.step([q.input for q in pending])
        k, t = result.tick, result.time
        acks = self._stage_rows(batch, pending, result)
        if not_applied:
            acks += self._stage_not_applied(batch, not_applied, k, t, len(pending), reason)
        self.controller.on_step(self.ctx, result)
        ended = result.outcome is not None
        if ended:
            self.outcome = result.outcome.to_dict()  # type: ignore[union-attr]
            self.controller.on_end(self.ctx, result.outcome)  # type: ignore[arg-type]
            batch.insert(
                OutcomeRow,
                {
                    "trial_id": self.trial_id,
                    "tick": result.outcome.tick,  # type: ignore[union-attr]
                    "time": result.outcome.time,  # type: ignore[union-attr]
                    "success": result.outcome.success,  # type: ignore[union-attr]
                    "reason": result.outcome.reason,  # type: ignore[union-attr]
                    "n_commands": self.n_commands,
                    "data": self.outcome,
                },
            )
        self._stage_windows(batch, k)
        self._view_version, view, patch = self.game.human_view_patch(self._view_version)
        if full:  # the game was rebuilt: send the whole view
            patch = dict(view)
        self.view = view
        tick_text = self._tick_text(k, t, patch)
        if pending:
            self.applied.append((k, [q.input for q in pending]))
        if (
            ended
            or pending
            or result.messages
            or result.game_events
            or k - self._last_checkpoint >= self.live.checkpoint_ticks
        ):
            self._last_checkpoint = k
            batch.update(Trial, self.trial_id, tick=k, time=t)
        if ended:
            self.transition(TrialStatus.ENDED, result.outcome.reason, batch)  # type: ignore[union-attr]

        def committed() -> None:
            self.committed_tick, self.committed_time, self.committed_view = k, t, view
            for ack in acks:
                self.acks[ack.seq] = ack
                self.queued_seqs.discard(ack.seq)
                self.broadcast(p.dump(ack), tick_start)
            self.broadcast(tick_text)
            if ended:
                self.broadcast(self.ended_message())

        batch.on_commit.append(committed)
        batch.on_error.append(self.fail)
        return batch

    def _stage_not_applied(
        self,
        batch: WriteSet,
        inputs: list[Pending],
        k: int,
        t: float,
        first_position: int,
        error: str,
    ) -> list[p.AckMessage]:
        reason = f"{p.NOT_APPLIED}: the server could not apply this input ({error})"
        acks = []
        for position, q in enumerate(inputs, start=first_position):
            batch.insert(
                TrialInput,
                {
                    "trial_id": self.trial_id,
                    "seq": q.seq,
                    "source": q.source,
                    "tick": k,
                    "time": t,
                    "position": position,
                    "kind": q.input.kind,
                    "payload": q.input.to_dict(),
                    "accepted": False,
                    "reason": reason,
                    "received_at": q.received_at,
                },
            )
            if q.seq is not None:
                acks.append(p.AckMessage(seq=q.seq, tick=k, accepted=False, reason=reason))
        return acks

    # The patch comes from the engine (only the keys whose value changed). The message log
    # only grows (the engine appends; old entries never change), and it is by far the view's
    # largest part: encode only the new entries, splicing them onto the cached JSON of the old
    # ones. The text is exactly what json would give (tests rebuild human_view from it).
    def _messages_json(self, messages: list[Any]) -> str:
        n, text, last = self._msg_cache
        if 0 < n <= len(messages) and messages[n - 1] == last:
            if n < len(messages):
                text = text[:-1] + "," + _dumps(messages[n:])[1:]
        else:
            text = _dumps(messages)
        self._msg_cache = (len(messages), text, messages[-1] if messages else None)
        return text

    def _tick_text(self, k: int, t: float, patch: dict[str, Any]) -> str:
        if MESSAGES not in patch:
            return _dumps({"v": 1, "type": "tick", "tick": k, "time": t, "patch": patch})
        messages = patch.pop(MESSAGES, _ABSENT)
        body = _dumps(patch)
        if messages is not _ABSENT:
            patch[MESSAGES] = messages
            mj = self._messages_json(messages) if isinstance(messages, list) else _dumps(messages)
            body = body[:-1] + ("," if len(body) > 2 else "") + '"messages":' + mj + "}"
        return f'{{"v":1,"type":"tick","tick":{_dumps(k)},"time":{_dumps(t)},"patch":{body}}}'

    def _stage_rows(
        self, batch: WriteSet, pending: list[Pending], result: StepResult
    ) -> list[p.AckMessage]:
        k, t, tid = result.tick, result.time, self.trial_id
        acks: list[p.AckMessage] = []
        # the engine answers every input, in input order: applied, or rejected with the reason
        for position, (q, answer) in enumerate(zip(pending, result.inputs, strict=True)):
            payload = q.input.to_dict()
            reason, accepted = answer.reason, answer.applied
            batch.insert(
                TrialInput,
                {
                    "trial_id": tid,
                    "seq": q.seq,
                    "source": q.source,
                    "tick": k,
                    "time": t,
                    "position": position,
                    "kind": q.input.kind,
                    "payload": payload,
                    "accepted": accepted,
                    "reason": reason,
                    "received_at": q.received_at,
                },
            )
            if q.seq is not None:
                acks.append(p.AckMessage(seq=q.seq, tick=k, accepted=accepted, reason=reason))
            elif accepted:
                is_level = isinstance(q.input, SetAutonomy)
                batch.insert(
                    AutonomyChange,
                    {
                        "trial_id": tid,
                        "tick": k,
                        "time": t,
                        "robot": q.input.robot,  # type: ignore[union-attr]
                        "level": q.input.level if is_level else None,  # type: ignore[union-attr]
                        "repair": None if is_level else sorted(q.input.strategies),  # type: ignore[union-attr]
                        "source": "controller",
                    },
                )
        for position, m in enumerate(result.messages):
            e = m.event
            if is_command(e):
                self.n_commands += 1
            batch.insert(
                RelationalEventRow,
                {
                    "trial_id": tid,
                    "tick": k,
                    "position": position,
                    "time": e.time,
                    "sender": e.sender,
                    "receiver": e.receiver,
                    "type": e.type,
                    "weight": e.weight,
                    "text": m.text,
                    "strategy": m.strategy,
                    "data": m.data,
                },
            )
        for position, g in enumerate(result.game_events):
            batch.insert(
                GameEventRow,
                {
                    "trial_id": tid,
                    "tick": g.tick,
                    "position": position,
                    "time": g.time,
                    "kind": g.kind,
                    "actor": g.actor,
                    "data": g.data,
                },
            )
        return acks

    def _stage_windows(self, batch: WriteSet, k: int) -> None:
        if not self._windows:
            return
        windows, self._windows = self._windows, []
        for w in windows:
            batch.insert(TrustWindow, {"trial_id": self.trial_id, "tick": k, **w})

    def fail(self, exc: BaseException | None = None) -> None:
        """The database refused this room's rows: stop it (its memory is ahead of the log)."""
        if self.failed:
            return
        self.failed = True
        log.error("trial %s stopped: its rows could not be committed (%s)", self.trial_id, exc)
        self.broadcast(
            p.dump(p.ErrorMessage(code="server_error", message="the trial could not be saved"))
        )
        self.close_all(CLOSE_SERVER_ERROR)
        self._on_status(self, self.status, self.status)


__all__ = ["Connection", "IllegalTransition", "Pending", "TrialRoom"]
