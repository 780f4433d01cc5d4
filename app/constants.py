"""Values every layer agrees on, each defined once (this module imports nothing of the app)."""

from __future__ import annotations

import enum

#: the two robots of the team, in display order
ROBOTS: tuple[str, str] = ("R1", "R2")

#: the largest signed 32-bit integer: seeds and sequence numbers fit one everywhere (JSON, the
#: database, numpy, the browser's integers)
INT32_MAX = 2**31 - 1
#: the largest seed (scenarios, participants, demo trials); drawn ones come from
#: ``range(SEED_MAX)``
SEED_MAX = INT32_MAX

#: random bytes of the opaque identifiers (``secrets.token_urlsafe(n)``: 4n/3 characters)
TRIAL_TOKEN_BYTES = 24  # a trial's token, in its play and websocket URLs
PARTICIPANT_CODE_BYTES = 16  # a study participant's code, in every URL of theirs
SESSION_CODE_BYTES = 12  # a demo visit's code (never in a URL)
#: the longest and shortest token or code a URL may carry (anything else is unknown at once)
TOKEN_MIN_LENGTH, TOKEN_MAX_LENGTH = 8, 64


class SeedStream(enum.IntEnum):
    """Keys of the independent random streams derived from one seed.

    The game's streams are ``SeedSequence(seed, spawn_key=(key,))`` children of the trial seed;
    the participant and bot streams are ``default_rng([seed, ..., key])``. Changing a key changes
    every scenario or assignment drawn with it, so they are fixed here once.
    """

    PLACEMENT = 0  # building positions
    FIRE = 1  # which buildings burn
    VICTIMS = 2  # victims per building and their injuries
    GAS = 3  # the gas leak's building and time
    OBEY = 10  # a robot's obey/refuse draws
    HUMAN_COMMANDS = 100  # the scripted human's commands
    HUMAN_PACE = 101  # the scripted human's reaction times
    ASSIGNMENT = 0x5A2  # a study participant's practice robots, scenarios and trial orders
    BOT = 0xB07  # a bot's own choices (page answers it draws itself)
    BOT_PERSON = 0x9E7  # the seed of a bot's synthetic participant
    SYNTHETIC = 0x9A27  # a synthetic participant's streams (traits, trials, answers)
    SIMULATED = 0x51A  # the seed of participant i of a simulated study


__all__ = [
    "INT32_MAX",
    "PARTICIPANT_CODE_BYTES",
    "ROBOTS",
    "SEED_MAX",
    "SESSION_CODE_BYTES",
    "TOKEN_MAX_LENGTH",
    "TOKEN_MIN_LENGTH",
    "TRIAL_TOKEN_BYTES",
    "SeedStream",
]
