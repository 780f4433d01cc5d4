"""A trial replayed for the console's replay viewer, every tick checked against its log.

The engine replays a trial exactly from its seed, settings, initial autonomy and logged inputs
(controls included). :func:`load_log` reads what the database keeps of a trial (its inputs
with the engine's answer to each, its relational and game events, its outcome, the trust
windows and autonomy changes) as plain values, so that :func:`replay_log` can run in the
server's compute process. :func:`replay_log` steps the game tick by tick and compares each
tick with the log: the answer to every input (applied, or rejected with the same reason), the
relational events, the game events, and the outcome (its tick, success and reason); and the
trial's controller (a study game's trust filter and strategy), rebuilt from its configuration
and run beside it, must issue the controls logged for the next tick and record the trust
windows logged at this one. The first tick where anything differs is reported ("replay differs
at tick N") with what differs.

The viewer is sent the replayed frames, so it never applies a game rule itself: the full state
(the participant's view and what only the robots know) at tick 0, then one list of patch
operations per tick (``["s", path, value]`` sets the value at ``path``, ``["a", path, items]``
appends to the list there), and a digest of every tick's full state (:func:`state_digest`).
"""

from __future__ import annotations

import gzip
import hashlib
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import orjson
from sqlalchemy.orm import Session

from app.console import trial_details as details
from app.data.models import GameEventRow, RelationalEventRow, Trial, TrialStatus
from app.data.repositories import trials as trials_repo
from app.game.engine import Game
from app.game.inputs import SetAutonomy, SetRepair, restore_input
from app.game.types import Outcome
from app.live.rooms.controller import TrialContext
from app.live.rooms.messages import NOT_APPLIED
from app.live.trials.factory import build_game
from app.study.controller import study_controllers
from app.trust.events import COMMAND_TYPES, HUMAN

#: a trust window whose posterior mean is this much below the robot's previous one is a drop
TRUST_DROP = 0.05
#: at most this many differing ticks are listed (the first is described in full)
MAX_LISTED = 50


@dataclass
class TrialLog:
    """What the database keeps of one trial, as plain (picklable) values."""

    trial_id: int
    token: str
    kind: str
    status: str
    seed: int
    settings: dict[str, Any]
    autonomy: dict[str, float]
    #: initial repair strategies {robot: [...]}
    repair: dict[str, list[str]]
    #: last tick whose rows are committed
    tick: int
    #: tick -> the inputs logged at it, in order: {"payload", "accepted", "reason", "source"}
    inputs: dict[int, list[dict[str, Any]]] = field(default_factory=dict)
    #: tick -> the relational events logged at it, in order
    relational: dict[int, list[dict[str, Any]]] = field(default_factory=dict)
    #: tick -> the game events logged at it, in order
    game: dict[int, list[dict[str, Any]]] = field(default_factory=dict)
    outcome: dict[str, Any] | None = None
    #: the trial's controller and its configuration (run again to check its decisions)
    controller: str | None = None
    controller_config: dict[str, Any] = field(default_factory=dict)
    #: tick -> the trust windows the controller recorded at it
    windows: dict[int, list[dict[str, Any]]] = field(default_factory=dict)
    #: what the viewer shows beside the map (not replayed: the console's own rows)
    info: dict[str, Any] = field(default_factory=dict)


def _relational(row: RelationalEventRow) -> dict[str, Any]:
    return {
        "time": row.time,
        "sender": row.sender,
        "receiver": row.receiver,
        "type": row.type,
        "weight": row.weight,
        "text": row.text,
        "strategy": row.strategy,
        "data": row.data or {},
    }


def _game_event(row: GameEventRow) -> dict[str, Any]:
    return {"time": row.time, "kind": row.kind, "actor": row.actor, "data": row.data or {}}


def _by_tick(rows: Iterable[Any], shape: Any) -> dict[int, list[dict[str, Any]]]:
    out: dict[int, list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        out[row.tick].append(shape(row))
    return dict(out)


def load_log(s: Session, trial: Trial) -> TrialLog:
    """Everything logged of ``trial`` up to its last committed tick (one read; any thread).

    Rows of a tick past ``trial.tick`` (a running trial's tick being committed meanwhile, on a
    database that shows each statement the newest commits) are left out, so a running trial
    is replayed to the tick its row says is committed.
    """
    until = trial.tick
    outcome_row = trials_repo.outcome_of(s, trial.id)
    outcome = None
    if outcome_row is not None and outcome_row.tick <= until:
        outcome = {
            "tick": outcome_row.tick,
            "time": outcome_row.time,
            "success": outcome_row.success,
            "reason": outcome_row.reason,
            "commands": outcome_row.n_commands,
        }
    inputs = _by_tick(
        trials_repo.logged_inputs(s, trial.id, until_tick=until),
        lambda r: {
            "payload": r.payload,
            "accepted": r.accepted,
            "reason": r.reason,
            "source": r.source,
        },
    )
    relational_rows = trials_repo.relational_events(s, trial.id, until_tick=until)
    info = details.trial_details(s, trial)
    info["messages"] = [
        {
            "tick": r.tick,
            "time": round(r.time, 2),
            "sender": r.sender,
            "receiver": r.receiver,
            "type": r.type,
            "text": r.text,
            "strategy": r.strategy,
        }
        for r in relational_rows
    ]
    info["autonomy"] = [
        {"tick": a.tick, "time": a.time, "robot": a.robot, "level": a.level,
         "repair": a.repair, "source": a.source}
        for a in trials_repo.autonomy_changes(s, trial.id, until_tick=until)
    ]  # fmt: skip
    info["windows"] = [w for w in info["windows"] if w["tick"] <= until]
    windows = _by_tick(
        trials_repo.trust_windows_until(s, trial.id, until_tick=until),
        lambda w: {
            "robot": w.robot,
            "window": w.window,
            "t_start": w.t_start,
            "t_end": w.t_end,
            "posterior": w.posterior,
            "level": w.level,
            "data": w.data or {},
        },
    )
    return TrialLog(
        trial_id=trial.id,
        token=trial.token,
        kind=trial.kind,
        status=trial.status,
        seed=trial.seed,
        settings=dict(trial.settings or {}),
        autonomy={k: float(v) for k, v in (trial.autonomy or {}).items()},
        repair={k: list(v) for k, v in (trial.repair or {}).items()},
        tick=until,
        inputs=inputs,
        relational=_by_tick(relational_rows, _relational),
        game=_by_tick(trials_repo.game_events(s, trial.id, until_tick=until), _game_event),
        outcome=outcome,
        controller=trial.controller,
        controller_config=dict(trial.controller_config or {}),
        windows=windows,
        info=info,
    )


# -- comparing a tick with its log ----------------------------------------------------------
def _jsonable(value: Any) -> Any:
    if hasattr(value, "tolist"):  # a NumPy scalar or array
        return value.tolist()
    raise TypeError(f"not JSON: {type(value).__name__}")


def _plain(value: Any) -> Any:
    """``value`` as the database gives it back (JSON: tuples are lists, keys strings)."""
    return orjson.loads(orjson.dumps(value, default=_jsonable))


def _describe(item: Mapping[str, Any]) -> str:
    return orjson.dumps(item, option=orjson.OPT_SORT_KEYS).decode()


def _compare_lists(
    what: str, logged: list[dict[str, Any]], replayed: list[dict[str, Any]]
) -> str | None:
    for i, (a, b) in enumerate(zip(logged, replayed, strict=False)):
        if a != b:
            return f"{what} {i + 1}: logged {_describe(a)}, replayed {_describe(b)}"
    if len(logged) != len(replayed):
        return (
            f"{len(logged)} {what}s logged, {len(replayed)} replayed"
            + (f" (first extra: replayed {_describe(replayed[len(logged)])})"
               if len(replayed) > len(logged) else
               f" (first missing: logged {_describe(logged[len(replayed)])})")
        )  # fmt: skip
    return None


def check_tick(
    logged_inputs: list[dict[str, Any]],
    answers: list[tuple[bool, str | None]],
    logged_relational: list[dict[str, Any]],
    replayed_relational: list[dict[str, Any]],
    logged_game: list[dict[str, Any]],
    replayed_game: list[dict[str, Any]],
) -> str | None:
    """What differs between one tick's log and its replay (None: nothing)."""
    applied = [i for i in logged_inputs if not (i["reason"] or "").startswith(NOT_APPLIED)]
    for n, (logged, (accepted, reason)) in enumerate(zip(applied, answers, strict=True)):
        if (logged["accepted"], logged["reason"]) != (accepted, reason):
            kind = logged["payload"].get("type", "input")
            return (
                f"input {n + 1} ({kind}): logged "
                f"{'applied' if logged['accepted'] else 'rejected: ' + str(logged['reason'])}, "
                f"replayed {'applied' if accepted else 'rejected: ' + str(reason)}"
            )
    return _compare_lists("relational event", logged_relational, replayed_relational) or (
        _compare_lists("game event", logged_game, replayed_game)
    )


# -- frames ---------------------------------------------------------------------------------
_SORTED = orjson.OPT_SORT_KEYS


def state_digest(state: Mapping[str, Any]) -> str:
    """A tick's full state in 16 hex digits: SHA-256 of its JSON with sorted keys."""
    return hashlib.sha256(orjson.dumps(state, option=_SORTED)).hexdigest()[:16]


def diff(old: Any, new: Any, path: list[Any], ops: list[list[Any]]) -> None:
    """The patch operations that turn ``old`` into ``new`` (JSON values), added to ``ops``."""
    if old == new:
        return
    if type(old) is dict and type(new) is dict and old.keys() == new.keys():
        for key, value in new.items():
            before = old[key]
            if before == value:
                continue
            if type(value) is dict or type(value) is list:
                diff(before, value, [*path, key], ops)
            else:
                ops.append(["s", [*path, key], value])
        return
    if type(old) is list and type(new) is list and len(new) > len(old) and new[: len(old)] == old:
        ops.append(["a", path, new[len(old) :]])
        return
    ops.append(["s", path, new])


def patch(state: Any, ops: Iterable[list[Any]]) -> Any:
    """``state`` with the operations of :func:`diff` applied (a new value; the old is kept)."""
    for op, path, value in ops:
        if not path:
            state = value if op == "s" else [*state, *value]
            continue
        state = _copy(state)
        parent = state
        for key in path[:-1]:
            parent[key] = _copy(parent[key])
            parent = parent[key]
        last = path[-1]
        parent[last] = value if op == "s" else [*parent[last], *value]
    return state


def _copy(value: Any) -> Any:
    return dict(value) if isinstance(value, dict) else list(value)


class FrameEncoder:
    """Each tick's full state as the patch from the previous tick's, and its digest.

    Every top-level value is encoded (sorted keys); only those whose JSON changed are decoded
    and compared further (:func:`diff`), and the digest is taken over the values' encodings
    joined as one object, which are exactly the bytes of :func:`state_digest`.
    """

    def __init__(self, state: Mapping[str, Any]) -> None:
        self._reset(state)
        self.initial = dict(self._values)

    def _reset(self, state: Mapping[str, Any]) -> None:
        self._keys = sorted(state)
        self._prefix = {k: orjson.dumps(k) + b":" for k in self._keys}
        self._encoded = {k: orjson.dumps(state[k], option=_SORTED) for k in self._keys}
        self._values = {k: orjson.loads(b) for k, b in self._encoded.items()}

    def patch(self, state: Mapping[str, Any]) -> list[list[Any]]:
        """The operations from the last state to ``state`` (which becomes the last)."""
        if sorted(state) != self._keys:
            self._reset(state)
            return [["s", [], dict(self._values)]]
        ops: list[list[Any]] = []
        encoded, values = self._encoded, self._values
        for key in self._keys:
            data = orjson.dumps(state[key], option=_SORTED)
            if data != encoded[key]:
                value = orjson.loads(data)
                diff(values[key], value, [key], ops)
                values[key], encoded[key] = value, data
        return ops

    def digest(self) -> str:
        """:func:`state_digest` of the last state."""
        body = b",".join(self._prefix[k] + self._encoded[k] for k in self._keys)
        return hashlib.sha256(b"{" + body + b"}").hexdigest()[:16]


# -- the trial's controller, run again -------------------------------------------------------
class _Room:
    """The room a replayed trial's controller sees: what it issues and records is kept here,
    to be compared with the log (the game itself is stepped with the logged inputs)."""

    def __init__(self, log: TrialLog, game: Game) -> None:
        self.trial_id = log.trial_id
        self.token = log.token
        self.kind = log.kind
        self.controller_config = dict(log.controller_config)
        self.game = game
        self.controls: list[dict[str, Any]] = []
        self.windows: list[dict[str, Any]] = []

    def enqueue_control(self, control: SetAutonomy | SetRepair) -> None:
        self.controls.append(control.to_dict())

    def record_window(self, **row: Any) -> None:
        self.windows.append(row)

    def take(self) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
        """The controls issued and the windows recorded since the last call."""
        out = _plain(self.controls), _plain(self.windows)
        self.controls, self.windows = [], []
        return out


def _controller(log: TrialLog, game: Game) -> tuple[Any, TrialContext | None, _Room | None, str]:
    """The trial's controller rebuilt from its name and configuration, with its context; or why
    it cannot be (then its decisions are not checked)."""
    if not log.controller or log.controller == "none":
        return None, None, None, "the trial has no controller"
    try:
        controller = study_controllers().make(log.controller, log.controller_config)
    except (KeyError, ValueError) as exc:  # e.g. a simulation's latent trust, not in the log
        return None, None, None, f"its controller cannot be rebuilt here ({exc})"
    room = _Room(log, game)
    return controller, TrialContext(room), room, ""


# -- the replay -----------------------------------------------------------------------------
@dataclass
class Check:
    """What the replay found against the log."""

    ticks: int = 0  # ticks replayed and compared
    #: why the controller's decisions (controls, trust windows) were not checked ("": they were)
    controller: str = ""
    differs_at: int | None = None
    problem: str | None = None
    differing: list[int] = field(default_factory=list)

    def record(self, tick: int, problem: str | None) -> None:
        if problem is None:
            return
        if self.differs_at is None:
            self.differs_at, self.problem = tick, problem
        if len(self.differing) < MAX_LISTED:
            self.differing.append(tick)

    def as_dict(self) -> dict[str, Any]:
        message = None
        if self.differs_at is not None:
            message = f"replay differs at tick {self.differs_at}: {self.problem}"
        return {
            "ok": self.differs_at is None,
            "ticks": self.ticks,
            "differs_at": self.differs_at,
            "problem": self.problem,
            "message": message,
            "differing_ticks": self.differing,
            "controller_checked": not self.controller,
            "controller_note": self.controller or None,
        }


def _marks(info: Mapping[str, Any]) -> dict[str, list[int]]:
    """The ticks the viewer jumps to: commands, repair messages, trust drops."""
    commands = sorted({
        m["tick"] for m in info["messages"] if m["sender"] == HUMAN and m["type"] in COMMAND_TYPES
    })  # fmt: skip
    repairs = sorted({m["tick"] for m in info["messages"] if m["strategy"]})
    drops: set[int] = set()
    last: dict[str, float] = {}
    for w in sorted(info["windows"], key=lambda w: (w["robot"], w["window"])):
        before = last.get(w["robot"])
        if before is not None and w["mean"] <= before - TRUST_DROP:
            drops.add(w["tick"])
        last[w["robot"]] = w["mean"]
    return {"command": commands, "repair": repairs, "trust_drop": sorted(drops)}


def replay_log(log: TrialLog, start: int = 0, stop: int | None = None) -> dict[str, Any]:
    """``log``'s trial replayed and checked from tick 1, with the frames of ticks ``start`` to
    ``stop`` (JSON-able).

    An ended trial is replayed to its outcome, any other to its last committed tick (its
    ``last_tick``); ``stop`` ends the replay sooner. Ticks up to ``start`` are stepped and
    checked but not encoded, which costs a small part of a frame, so a viewer can ask for a
    short first piece and show it at once, then for the rest. Once the replay is ``done``,
    rows logged past the tick it ended at, or an outcome the log has and the replay did not
    reach, are differences too. The answer's ``check`` covers ticks 1 to ``to``.
    """
    game = build_game(
        {"seed": log.seed, "settings": log.settings, "autonomy": log.autonomy,
         "repair": log.repair}
    )  # fmt: skip
    ended = log.status == TrialStatus.ENDED and log.outcome is not None
    last = log.outcome["tick"] if ended and log.outcome is not None else log.tick
    start = max(0, min(start, last))
    until = last if stop is None else max(start, min(stop, last))
    frames = FrameEncoder(game.full_state()) if start == 0 else None
    digests = [frames.digest()] if frames is not None else []
    patches: list[list[list[Any]]] = []
    check = Check()
    controller, ctx, room, check.controller = _controller(log, game)
    issued: list[dict[str, Any]] = []
    if controller is not None and ctx is not None and room is not None:
        controller.on_start(ctx)
        issued, _ = room.take()
    while game.tick < until and game.outcome is None:
        k = game.tick + 1
        logged = log.inputs.get(k, [])
        inputs = [
            restore_input(i["payload"])
            for i in logged
            if not (i["reason"] or "").startswith(NOT_APPLIED)
        ]
        result = game.step(inputs)
        problem = check_tick(
            logged,
            [(a.applied, a.reason) for a in result.inputs],
            log.relational.get(k, []),
            [_plain(m.to_dict()) for m in result.messages],
            log.game.get(k, []),
            [_plain({"time": g.time, "kind": g.kind, "actor": g.actor, "data": g.data})
             for g in result.game_events],
        )  # fmt: skip
        if problem is None and result.outcome is not None:
            problem = _outcome_problem(log.outcome, result.outcome)
        if controller is not None and ctx is not None and room is not None:
            logged_controls = [i["payload"] for i in logged if i["source"] == "controller"]
            controller.on_step(ctx, result)
            if result.outcome is not None:
                controller.on_end(ctx, result.outcome)
            controls, windows = room.take()
            problem = (
                problem
                or _compare_lists("controller input", logged_controls, issued)
                or _compare_lists("trust window", log.windows.get(k, []), windows)
            )
            issued = controls  # applied at the next tick
        check.record(k, problem)
        check.ticks += 1
        if frames is not None:
            patches.append(frames.patch(game.full_state()))
            digests.append(frames.digest())
        elif k == start:
            frames = FrameEncoder(game.full_state())
    end = game.tick
    done = end == last or game.outcome is not None
    if done:
        if game.outcome is None and log.outcome is not None:
            check.record(log.outcome["tick"], "the log has an outcome the replay did not reach")
        later = [t for rows in (log.inputs, log.relational, log.game) for t in rows if t > end]
        if later:
            check.record(min(later), f"rows logged after tick {end}, where the replay ended")
    return {
        "trial": log.info,
        "tick_rate": game.settings.tick_rate,
        "last_tick": end if done else last,
        "from": start,
        "to": end,
        "done": done,
        "initial": frames.initial if frames is not None and start == 0 else None,
        "patches": patches,
        "digests": digests,
        "check": check.as_dict(),
        "marks": _marks(log.info),
    }


def _outcome_problem(logged: Mapping[str, Any] | None, replayed: Outcome) -> str | None:
    if logged is None:
        return f"the replay reached an outcome ({replayed.reason}) the log does not have"
    mine = (replayed.tick, replayed.success, replayed.reason)
    theirs = (logged["tick"], logged["success"], logged["reason"])
    if mine != theirs:
        return f"outcome: logged {theirs}, replayed {mine}"
    return None


def replay_gzip(log: TrialLog, start: int = 0, stop: int | None = None) -> bytes:
    """:func:`replay_log` as gzipped JSON: what the console sends (a 300 s game's frames are
    about 2 MB of JSON, a tenth of that gzipped). Runs in the server's compute process."""
    return gzip.compress(orjson.dumps(replay_log(log, start, stop)), compresslevel=5)


__all__ = [
    "TRUST_DROP",
    "Check",
    "FrameEncoder",
    "TrialLog",
    "check_tick",
    "diff",
    "load_log",
    "patch",
    "replay_gzip",
    "replay_log",
    "state_digest",
]
