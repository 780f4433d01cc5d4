"""A trial room: one running trial, its engine, its queued inputs and its open connections.

Handlers only enqueue (:meth:`TrialRoom.handle_text`); the tick clock calls :meth:`TrialRoom.step`,
which applies the queued inputs, adds the tick's rows to the clock's shared write set, and
registers what to send once that write set is committed: the acks, then the tick message. So
nothing a participant sees or is told is lost by a crash: a participant only ever sees
committed ticks.

Everything here runs on the event loop; the room is never touched from another thread.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from app.data.models import TRIAL_MACHINE, Trial, TrialStatus, utcnow
from app.data.state_machine import IllegalTransition
from app.game.inputs import Abandon, Input, SetAutonomy, SetRepair
from app.i18n import N_, Message
from app.live.metrics import LiveMetrics
from app.live.rooms import messages as p
from app.live.rooms.connection import CLOSE_SERVER_ERROR, CLOSE_TOO_MANY, Connection, Sender
from app.live.rooms.controller import NullController, TrialContext, TrialController
from app.live.rooms.encoding import TickEncoder
from app.live.rooms.input_gate import Pending, check_participant_input
from app.live.rooms.rerun import FailedTickRerun, TickState
from app.live.rooms.tick_rows import (
    stage_events,
    stage_inputs,
    stage_not_applied,
    stage_outcome,
    stage_transition,
    stage_windows,
)
from app.live.settings import LiveSettings
from app.live.storage.writer import WriteSet

if TYPE_CHECKING:
    from app.game.engine import Game

log = logging.getLogger(__name__)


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
        on_input: Callable[[TrialRoom], None] | None = None,
        on_disconnect: dict[str, Any] | None = None,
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
        #: runs a failed tick again without its inputs on a fresh game and controller of this
        #: trial; None: a failed tick stops the trial
        self._rerun = FailedTickRerun(rebuild) if rebuild is not None else None
        #: told when a participant's input starts waiting for the next tick (to run it early)
        self._on_input = on_input
        #: (tick, inputs) of every tick that applied inputs, to rebuild the game in memory
        self.applied: list[tuple[int, list[Input]]] = []
        self.controller: TrialController = controller or NullController()
        #: the disconnect policy (app.live.policy); None: invalid after live.pause_limit
        self.on_disconnect = on_disconnect
        #: the policy has been applied (the game went on without its participant, or ended)
        self.policy_applied: str | None = None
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
        #: counts commits of rows a console view shows (messages, windows, autonomy changes,
        #: outcome, status): a watcher reads the database again only when it moved
        self.rows_version = 0
        self._paused_seconds = 0.0
        self._encoder = TickEncoder()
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
        """Add a connection: send it the state; start the trial if it was pending, or resume it
        if it was paused (then every connection, this one included, gets ``resumed``)."""
        if len(self.connections) >= self.live.max_connections:
            message = Message("at most {n} connections per trial", n=self.live.max_connections)
            conn.send(p.dump(p.ErrorMessage(code=p.RATE_LIMITED, message=message)))
            conn.close(CLOSE_TOO_MANY)
            return False
        resuming = self.status is TrialStatus.PAUSED
        if self.status in (TrialStatus.PENDING, TrialStatus.PAUSED):
            self.transition(TrialStatus.RUNNING, "reconnected" if resuming else "connected")
        self.connections.append(conn)
        conn.send(self.state_message())
        if resuming:  # after the state, so the socket that resumed the trial is told too
            self.broadcast(
                p.dump(p.ResumedMessage(tick=self.committed_tick, time=self.committed_time))
            )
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

    def broadcast_batch(self, texts: list[str], acks: int, tick_start: float) -> None:
        """``texts`` in order to every connection, the first ``acks`` of them acks (their
        latency measured from ``tick_start``); a :class:`Connection` writes them at once."""
        for conn in self.connections:
            if isinstance(conn, Connection):
                conn.send_batch(texts, acks, tick_start)
            else:  # a stand-in (the simulation's, a bench's)
                for i, text in enumerate(texts):
                    conn.send(text, tick_start if i < acks else None)

    def close_all(self, code: int) -> None:
        for conn in list(self.connections):
            conn.close(code)
        self.connections.clear()

    # -- status ------------------------------------------------------------------------------
    def transition(
        self, new: TrialStatus, reason: str | None = None, batch: WriteSet | None = None
    ) -> None:
        """Move to ``new`` (checked by :data:`~app.data.models.TRIAL_MACHINE`: an illegal move is
        an :class:`~app.data.state_machine.IllegalTransition` and changes nothing) and log it
        durably.

        A failed room (:meth:`fail`) writes nothing more: its memory is ahead of the log (its
        game's tick too), and its trial is rebuilt from the log (:class:`app.live.trials.revival.Revival`)."""
        if self.failed:
            return
        old = self.status
        TRIAL_MACHINE.check(old, new, f"trial {self.trial_id}")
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
        stage_transition(
            ws, self.trial_id, tick=self.game.tick, old=str(old), new=str(new), reason=reason,
            at=utcnow(), values=values,
        )  # fmt: skip
        ws.on_commit.append(self._rows_committed)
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
    def handle_text(self, conn: Sender, text: str | bytes) -> None:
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
            message = N_("the server could not handle this message")
            conn.send(p.dump(p.ErrorMessage(code=p.SERVER_ERROR, message=message)))

    def _enqueue_participant(self, conn: Sender, msg: p.InputMessage) -> None:
        seq = msg.seq
        if seq in self.acks:  # a resend of an applied input: same answer, nothing applied
            conn.send(p.dump(self.acks[seq]))
            return
        if seq in self.queued_seqs:  # already waiting; its ack will come
            return
        inp = check_participant_input(
            msg,
            status=self.status,
            last_seq=self.last_seq,
            n_inputs=len(self.acks) + len(self.queued_seqs),
            n_waiting=len(self.pending),
            live=self.live,
        )
        self.last_seq = seq
        self.queued_seqs.add(seq)
        self.pending.append(Pending(seq, inp, utcnow(), self._loop_time()))
        if self._on_input is not None:
            self._on_input(self)

    def enqueue_control(self, control: SetAutonomy | SetRepair | Abandon) -> None:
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
        if pending:
            waited = self.metrics.input_wait
            for q in pending:
                if q.seq is not None:
                    waited.add(tick_start - q.queued)
        saved = self._save()
        try:
            local = self.run_tick(pending, [], tick_start)
        except Exception as exc:
            if self._rerun is None:
                raise
            log.exception(
                "trial %s: tick %s failed with %d input(s); running it again without them",
                self.trial_id,
                saved.tick + 1,
                len(pending),
            )
            local = self._rerun.run(self, pending, saved, tick_start, exc)
        batch.merge(local)

    def _save(self) -> TickState:
        return TickState(
            self.game.tick,
            self.n_commands,
            list(self._windows),
            self._encoder.cache,
            self._view_version,
            self.view,
            self._last_checkpoint,
            self.outcome,
            self.status,
        )

    def restore(self, saved: TickState, game: Game, controller: TrialController) -> TrialContext:
        """The room as it was before a failed tick, with a rebuilt game and controller (which
        the rerun replays to the saved tick); the controller's new context."""
        self.n_commands = saved.n_commands
        self._windows = saved.windows
        self._encoder.cache = saved.encoder_cache
        self._view_version, self.view = saved.view_version, saved.view
        self._last_checkpoint = saved.last_checkpoint
        self.outcome, self.status = saved.outcome, saved.status
        self.pending = []
        self.game, self.controller = game, controller
        self.ctx = TrialContext(self)
        return self.ctx

    def refresh_view(self) -> None:
        self._view_version, self.view, _ = self.game.human_view_patch(None)

    def run_tick(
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
        acks = stage_inputs(batch, self.trial_id, pending, result)
        self.n_commands += stage_events(batch, self.trial_id, result)
        if not_applied:
            acks += stage_not_applied(batch, self.trial_id, not_applied, k, t, len(pending), reason)
        self.controller.on_step(self.ctx, result)
        outcome = result.outcome
        if outcome is not None:
            self.outcome = outcome.to_dict()
            self.controller.on_end(self.ctx, outcome)
            stage_outcome(batch, self.trial_id, outcome, self.outcome, self.n_commands)
        ended = outcome is not None
        shown = bool(ended or result.messages or self._windows)
        shown = shown or any(q.seq is None for q in pending)  # an autonomy change
        logged_windows = bool(self._windows)
        if self._windows:
            windows, self._windows = self._windows, []
            stage_windows(batch, self.trial_id, k, windows)
        self._view_version, view, patch = self.game.human_view_patch(self._view_version)
        if full:  # the game was rebuilt: send the whole view
            patch = dict(view)
        self.view = view
        tick_text = self._encoder.tick_text(k, t, patch)
        if pending:
            self.applied.append((k, [q.input for q in pending]))
        if (
            ended
            or pending
            or result.messages
            or result.game_events
            or logged_windows  # else a resume replays to before them and logs them twice
            or k - self._last_checkpoint >= self.live.checkpoint_ticks
        ):
            self._last_checkpoint = k
            batch.update(Trial, self.trial_id, tick=k, time=t)
        if outcome is not None:
            self.transition(TrialStatus.ENDED, outcome.reason, batch)

        def committed() -> None:
            self.committed_tick, self.committed_time, self.committed_view = k, t, view
            if acks or ended:  # the acks, the tick, the end: one write to each connection
                texts = []
                for ack in acks:
                    self.acks[ack.seq] = ack
                    self.queued_seqs.discard(ack.seq)
                    texts.append(p.dump(ack))
                texts.append(tick_text)
                if ended:
                    texts.append(self.ended_message())
                self.broadcast_batch(texts, len(acks), tick_start)
            else:
                self.broadcast(tick_text)
            if shown:
                self.rows_version += 1

        batch.on_commit.append(committed)
        batch.on_error.append(self.fail)
        return batch

    def _rows_committed(self) -> None:
        self.rows_version += 1

    def fail(self, exc: BaseException | None = None) -> None:
        """The database refused this room's rows: stop it (its memory is ahead of the log)."""
        if self.failed:
            return
        self.failed = True
        log.error("trial %s stopped: its rows could not be committed (%s)", self.trial_id, exc)
        self.broadcast(
            p.dump(p.ErrorMessage(code="server_error", message=N_("the trial could not be saved")))
        )
        self.close_all(CLOSE_SERVER_ERROR)
        self._on_status(self, self.status, self.status)


__all__ = ["IllegalTransition", "TrialRoom"]
