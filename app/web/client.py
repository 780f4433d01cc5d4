"""What the server decides and the browser client needs to know, given to every page.

The page's scripts hold no copy of a server constant: ``templates/base.html`` puts
:func:`server_values` on ``<body data-server='…'>`` (JSON, as the page's other settings: no inline
script, which the page's CSP forbids) and ``static/js/server.js`` reads it. The model is also the
source of the client's types (``types/wire.d.ts``, ``scripts/js_types.py``).
"""

from __future__ import annotations

from functools import cache

from pydantic import BaseModel, ConfigDict

from app.constants import ROBOTS
from app.data.models import TrialStatus
from app.game.types import OUTCOME_TEXTS, SEEK, SHELTER
from app.i18n import N_
from app.live.rooms.connection import CLOSE_TRIAL_CLOSED, CLOSE_UNKNOWN
from app.live.rooms.messages import TRIAL_CLOSED, UNKNOWN_TRIAL, VERSION
from app.trust.events import HUMAN

#: what the result screen says of a trial that stopped without a game outcome, by its status
STOPPED_TEXTS: dict[str, str] = {
    TrialStatus.INVALID: N_("The trial was stopped because the connection was lost for too long."),
    TrialStatus.INTERRUPTED: N_("The trial was interrupted by a server restart."),
}


class ServerValues(BaseModel):
    """The server's constants a page's script uses (``data-server`` on the page's body)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    #: the websocket protocol's version (every message's ``v``)
    protocol_version: int
    #: close codes after which reconnecting is pointless (unknown trial; trial invalid or
    #: interrupted)
    final_close_codes: list[int]
    #: error codes the server sends before such a close
    final_error_codes: list[str]
    #: the place name of the shelter (a move's target, a location)
    shelter: str
    #: the human's name as a message's sender or receiver
    human: str
    #: the robots, in display order
    robots: list[str]
    #: the repair strategy whose message offers to resend the last instruction
    seek_confirmation: str
    #: the trial status while nobody is connected (the game waits)
    paused_status: str
    #: the status of a trial whose game reached its outcome
    ended_status: str
    #: the statuses of a trial stopped without a game outcome (invalid, interrupted)
    stopped_statuses: list[str]
    #: the result screen's sentence for each outcome reason and each stopped status (English:
    #: the page shows it in its language through its catalog, static/js/i18n.js)
    outcome_texts: dict[str, str]


@cache
def server_values() -> ServerValues:
    """The values themselves, taken from their definitions."""
    return ServerValues(
        protocol_version=VERSION,
        final_close_codes=[CLOSE_UNKNOWN, CLOSE_TRIAL_CLOSED],
        final_error_codes=[UNKNOWN_TRIAL, TRIAL_CLOSED],
        shelter=SHELTER,
        human=HUMAN,
        robots=list(ROBOTS),
        seek_confirmation=SEEK,
        paused_status=TrialStatus.PAUSED,
        ended_status=TrialStatus.ENDED,
        stopped_statuses=list(STOPPED_TEXTS),
        outcome_texts={**OUTCOME_TEXTS, **STOPPED_TEXTS},
    )


def server_values_json() -> dict[str, object]:
    """:func:`server_values` as the page's JSON (base.html's ``data-server``)."""
    return server_values().model_dump(mode="json")


__all__ = ["STOPPED_TEXTS", "ServerValues", "server_values", "server_values_json"]
