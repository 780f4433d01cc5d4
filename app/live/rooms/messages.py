"""The websocket protocol of a live trial (version 1), as Pydantic models.

One websocket per participant page, at ``/ws/trial/{trial_token}``. Every message is a JSON
object with ``"v": 1`` and a ``"type"``. See ``docs/protocol.md`` for the prose version.

Server -> client
    state    full participant view, on connect and on every reconnect
    tick     the top-level keys of the view that changed since the previous message
    ack      an input and everything it caused are committed to the database
    error    a message was malformed / unknown / out of place; it changed nothing
    resumed  it steps again
    ended    the trial is over; carries the outcome
    pong     answer to ping

Client -> server
    input    ``{"v":1,"type":"input","seq":int,"input":{...}}`` with ``input`` the ``to_dict()``
             form of a participant input of :mod:`app.game.inputs` (the one schema of an input:
             this module checks the envelope, the room the input)
    ping     ``{"v":1,"type":"ping"}``

Parsing the client side never raises past :func:`parse_client_message`: anything that is not a
well-formed version-1 message becomes a :class:`ProtocolError` carrying the error code to send.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import orjson
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from app.constants import INT32_MAX
from app.game.inputs import NOT_APPLIED as _NOT_APPLIED
from app.game.inputs import ParticipantInputSchema

VERSION = 1
#: Longest client message accepted, in characters (a real input is under 100).
MAX_MESSAGE_CHARS = 4096
#: Most ``[`` plus ``{`` characters a client message may hold (a real one has two): counted
#: before parsing, so no message can nest deeper than this.
MAX_CONTAINERS = 8
#: Largest input seq (a signed 32-bit integer, as the database stores it).
MAX_SEQ = INT32_MAX

# -- error codes ---------------------------------------------------------------------------
MALFORMED = "malformed"  # not JSON, not an object, or fields of the wrong shape
BAD_VERSION = "bad_version"  # "v" missing or not 1
UNKNOWN_TYPE = "unknown_type"  # "type" not one the client may send
BAD_INPUT = "bad_input"  # "input" is not a valid participant input
FORBIDDEN_INPUT = "forbidden_input"  # a control input (set_autonomy, ...) from a participant
TOO_LARGE = "too_large"  # message longer than MAX_MESSAGE_CHARS
DUPLICATE_SEQ = "duplicate_seq"  # seq already used by another input of this trial
OUT_OF_PLACE = "out_of_place"  # e.g. an input after the trial ended
RATE_LIMITED = "rate_limited"  # too many inputs queued for the next tick
UNKNOWN_TRIAL = "unknown_trial"  # the token names no trial (connection is then closed)
TRIAL_CLOSED = "trial_closed"  # the trial is invalid/interrupted (connection is then closed)
SERVER_ERROR = "server_error"  # the server failed on this message or could not save the trial
TRIAL_BUSY = "trial_busy"  # another worker hosts the trial right now (closed 1013: reconnect)
ERROR_CODES: tuple[str, ...] = (
    MALFORMED,
    BAD_VERSION,
    UNKNOWN_TYPE,
    BAD_INPUT,
    FORBIDDEN_INPUT,
    TOO_LARGE,
    DUPLICATE_SEQ,
    OUT_OF_PLACE,
    RATE_LIMITED,
    UNKNOWN_TRIAL,
    TRIAL_CLOSED,
    SERVER_ERROR,
    TRIAL_BUSY,
)
#: the start of an ack's ``reason`` for an input the server could not apply (app.game.inputs)
NOT_APPLIED = _NOT_APPLIED


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid")
    v: Literal[1] = 1


# -- server -> client ----------------------------------------------------------------------
class StateMessage(_Message):
    """The full participant view (``game.human_view()``); sent on every (re)connect."""

    type: Literal["state"] = "state"
    tick: int
    time: float
    time_scale: float
    tick_rate: float
    view: dict[str, Any]
    #: running | paused | ended | invalid | interrupted | pending
    status: str = "running"
    #: highest input seq the server has seen for this trial; a client continues at last_seq + 1
    last_seq: int = 0


class TickMessage(_Message):
    """Changed top-level keys of the view; ``view.update(patch)`` reproduces ``human_view()``."""

    type: Literal["tick"] = "tick"
    tick: int
    time: float
    patch: dict[str, Any]


class AckMessage(_Message):
    """Input ``seq`` was applied at ``tick`` and it and its events are committed."""

    type: Literal["ack"] = "ack"
    seq: int
    tick: int
    accepted: bool
    reason: str | None = None


class ErrorMessage(_Message):
    type: Literal["error"] = "error"
    seq: int | None = None
    code: str
    message: str


class ResumedMessage(_Message):
    type: Literal["resumed"] = "resumed"
    tick: int
    time: float


class EndedMessage(_Message):
    """The trial is over. ``status`` is ended (the game finished), invalid or interrupted."""

    type: Literal["ended"] = "ended"
    tick: int
    time: float
    status: str = "ended"
    outcome: dict[str, Any] | None = None


class PongMessage(_Message):
    type: Literal["pong"] = "pong"


ServerMessage = Annotated[
    StateMessage
    | TickMessage
    | AckMessage
    | ErrorMessage
    | ResumedMessage
    | EndedMessage
    | PongMessage,
    Field(discriminator="type"),
]
server_message_adapter: TypeAdapter[ServerMessage] = TypeAdapter(ServerMessage)


# -- client -> server ----------------------------------------------------------------------
# Strict: JSON types are taken as they are (seq "101", true or 3.0 is not an integer).
class _ClientModel(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class InputMessage(_ClientModel):
    v: Literal[1] = 1
    type: Literal["input"] = "input"
    seq: int = Field(ge=1, le=MAX_SEQ)
    #: a participant input of :mod:`app.game.inputs`, whose schema it is: checked once, by
    #: :func:`app.game.inputs.parse_participant_input` when the room takes it
    input: Annotated[dict[str, Any], ParticipantInputSchema]


class PingMessage(_ClientModel):
    v: Literal[1] = 1
    type: Literal["ping"] = "ping"


ClientMessage = InputMessage | PingMessage
CLIENT_TYPES: dict[str, type[InputMessage | PingMessage]] = {
    "input": InputMessage,
    "ping": PingMessage,
}


class ProtocolError(Exception):
    """A client message the server refuses; becomes an :class:`ErrorMessage`."""

    def __init__(self, code: str, message: str, seq: int | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.seq = seq

    def to_message(self) -> ErrorMessage:
        return ErrorMessage(seq=self.seq, code=self.code, message=self.message)


def _errors(exc: ValidationError) -> str:
    return "; ".join(
        f"{'.'.join(str(p) for p in err['loc']) or 'message'}: {err['msg']}"
        for err in exc.errors(include_url=False)
    )


def parse_client_message(text: str | bytes) -> ClientMessage:
    """The client message ``text`` encodes; :class:`ProtocolError` for anything else.

    The order of checks is part of the protocol: size, nesting, JSON object, version, type,
    fields. Nothing here raises anything but :class:`ProtocolError`.
    """
    if len(text) > MAX_MESSAGE_CHARS:
        raise ProtocolError(TOO_LARGE, f"message longer than {MAX_MESSAGE_CHARS} characters")
    opening = (b"[", b"{") if isinstance(text, bytes) else ("[", "{")
    if text.count(opening[0]) + text.count(opening[1]) > MAX_CONTAINERS:  # type: ignore[arg-type]  # both str or both bytes
        raise ProtocolError(
            MALFORMED, f"more than {MAX_CONTAINERS} arrays and objects in one message"
        )
    try:
        data = orjson.loads(text)  # strict JSON: no NaN, no Infinity, no lone surrogates
    except orjson.JSONDecodeError as exc:
        raise ProtocolError(MALFORMED, f"not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ProtocolError(MALFORMED, "a message must be a JSON object")
    raw_seq = data.get("seq")
    seq = raw_seq if type(raw_seq) is int and 1 <= raw_seq <= MAX_SEQ else None
    if type(data.get("v")) is not int or data.get("v") != VERSION:
        raise ProtocolError(
            BAD_VERSION, f"unsupported protocol version {data.get('v')!r}; use 1", seq
        )
    kind = data.get("type")
    model = CLIENT_TYPES.get(kind) if isinstance(kind, str) else None
    if model is None:
        raise ProtocolError(
            UNKNOWN_TYPE,
            f"unknown message type {kind!r}; expected one of {sorted(CLIENT_TYPES)}",
            seq,
        )
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ProtocolError(MALFORMED, f"bad {kind} message: {_errors(exc)}", seq) from None


def dump(message: BaseModel) -> str:
    """The JSON text of a server message."""
    return message.model_dump_json()


def diff_view(old: dict[str, Any] | None, new: dict[str, Any]) -> dict[str, Any]:
    """The top-level keys of ``new`` whose value differs from ``old`` (all of them if no old).

    ``old.update(diff_view(old, new)) == new`` holds as long as the view's key set never shrinks;
    the engine's ``human_view()`` always has the same keys (a key that disappeared would be sent
    as ``None``, which the client must then treat as absent).
    """
    if old is None:
        return dict(new)
    patch = {k: v for k, v in new.items() if k not in old or old[k] != v}
    for k in old.keys() - new.keys():
        patch[k] = None
    return patch


__all__ = [
    "CLIENT_TYPES",
    "ERROR_CODES",
    "MAX_CONTAINERS",
    "MAX_MESSAGE_CHARS",
    "MAX_SEQ",
    "NOT_APPLIED",
    "VERSION",
    "AckMessage",
    "ClientMessage",
    "EndedMessage",
    "ErrorMessage",
    "InputMessage",
    "PingMessage",
    "PongMessage",
    "ProtocolError",
    "ResumedMessage",
    "ServerMessage",
    "StateMessage",
    "TickMessage",
    "diff_view",
    "dump",
    "parse_client_message",
    "server_message_adapter",
]
