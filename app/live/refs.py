"""What the live manager hands out about trials (references, closed records, close codes) and
how it names them, apart from the manager so that its parts can share them."""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from typing import Any

from app.constants import TRIAL_TOKEN_BYTES

DEFAULT_AUTONOMY = {"R1": 0.9, "R2": 0.1}


def new_token() -> str:
    return secrets.token_urlsafe(TRIAL_TOKEN_BYTES)


@dataclass(frozen=True, slots=True)
class ClosedTrial:
    """A trial no room is kept for: over (ended, invalid, interrupted) and evicted."""

    trial_id: int
    token: str
    status: str
    tick: int
    time: float
    outcome: dict[str, Any] | None


@dataclass(frozen=True, slots=True)
class TrialRef:
    """A trial created for another worker to host (shared hosting): who plays it connects to
    whichever worker the proxy sends its socket to, and that one takes the lease."""

    trial_id: int
    token: str
    kind: str


class Busy:
    """Another live worker hosts the trial and did not hand it over in time."""

    def __init__(self, holder: str) -> None:
        self.holder = holder


#: close code: the trial is hosted by another worker right now; reconnect (RFC 6455 "try again")
CLOSE_TRY_AGAIN = 1013
#: close code: this worker stops hosting (it lost its lease); reconnect to reach the new host
CLOSE_SERVICE_RESTART = 1012
