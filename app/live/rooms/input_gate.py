"""What a room accepts into its queue: participant messages checked, inputs waiting for a tick.

Handlers only enqueue; the tick applies. :func:`check_participant_input` is the whole gate a
participant's input passes before it waits in the queue: the trial must be running, the
sequence number must be new, the input must parse, be a participant's kind and stay within the
trial's limits. Every refusal is a :class:`app.live.rooms.messages.ProtocolError` with its code.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from app.data.models import InputSource, TrialStatus
from app.game.inputs import Input, InputError, NotAParticipantInput, parse_participant_input
from app.i18n import N_, Message
from app.live.rooms import messages as p
from app.live.settings import LiveSettings

#: how a trial's status reads in a refusal ("the trial is paused"), as a text the page translates
STATUS_AS = {
    TrialStatus.PENDING: N_("pending"),
    TrialStatus.PAUSED: N_("paused"),
    TrialStatus.ENDED: N_("ended"),
    TrialStatus.INVALID: N_("invalid"),
    TrialStatus.INTERRUPTED: N_("interrupted"),
}


@dataclass(slots=True)
class Pending:
    """An input waiting for the next tick."""

    seq: int | None  # None for controller inputs
    input: Input
    received_at: datetime
    #: when it was queued, on the live server's clock (its wait for the tick is measured)
    queued: float = 0.0

    @property
    def source(self) -> str:
        return InputSource.PARTICIPANT if self.seq is not None else InputSource.CONTROLLER


def check_participant_input(
    msg: p.InputMessage,
    *,
    status: TrialStatus,
    last_seq: int,
    n_inputs: int,
    n_waiting: int,
    live: LiveSettings,
) -> Input:
    """The input ``msg`` carries, or a :class:`~app.live.rooms.messages.ProtocolError` saying why not.

    ``n_inputs`` counts the trial's inputs so far (applied and queued), ``n_waiting`` those
    queued for the next tick.
    """
    seq = msg.seq
    if status is not TrialStatus.RUNNING:
        words = STATUS_AS.get(status, str(status))
        raise p.ProtocolError(p.OUT_OF_PLACE, Message("the trial is {status}", status=words), seq)
    if seq <= last_seq:
        raise p.ProtocolError(
            p.DUPLICATE_SEQ,
            Message("seq {seq} is not above the last seq {last}", seq=seq, last=last_seq),
            seq,
        )
    try:
        inp = parse_participant_input(msg.input)
    except NotAParticipantInput as exc:
        raise p.ProtocolError(p.FORBIDDEN_INPUT, str(exc), seq) from None
    except InputError as exc:
        raise p.ProtocolError(p.BAD_INPUT, f"bad input: {exc}", seq) from None
    if n_inputs >= live.max_inputs_per_trial:
        raise p.ProtocolError(
            p.RATE_LIMITED,
            Message("this trial has {n} inputs already", n=live.max_inputs_per_trial),
            seq,
        )
    if n_waiting >= live.max_queued_inputs:
        raise p.ProtocolError(
            p.RATE_LIMITED,
            Message("more than {n} inputs waiting", n=live.max_queued_inputs),
            seq,
        )
    return inp


__all__ = ["STATUS_AS", "Pending", "check_participant_input"]
