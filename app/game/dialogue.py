"""Commands and replies (SPEC §1 "Responses", §4 repairs): the human's Status? and Go!, the
robot's decision to comply, obey or refuse, and what it says back after the reply delay.

Each reply is `(type, text, strategy, data)`; a report is composed when it is delivered, so it
tells what the robot does then. The sentences come from `settings.wording`.
"""

from __future__ import annotations

from typing import Any, Protocol

from app.game.inputs import Inquire, Instruct
from app.game.scenario import SHELTER
from app.game.state import Agent, GameState
from app.game.texts import REPORT_CONFIDENCE
from app.game.types import (
    CARRY,
    CARRYING,
    EXTINGUISH,
    INSTRUCTED,
    SEARCH,
    SEEK,
    SHUT,
    WAIT,
)
from app.trust.events import (
    COMPLY,
    HUMAN,
    INQUIRE,
    INSTRUCT,
    REFUSE,
    REPAIR,
    REPORT,
    RelationalEvent,
)

Reply = tuple[str, str, str | None, dict[str, Any]]


class Obeys(Protocol):
    """What the dialogue needs of the robots' planner (`app.game.planner.Planner` has it)."""

    def obey(self, a: Agent, k: int, b: int) -> None:
        """Robot `a` obeys an instruction to building `b` at tick `k`."""


class Dialogue:
    """The commands of the human and the replies of the robots in `state`; an obeyed
    instruction goes to `robots`."""

    def __init__(self, state: GameState, robots: Obeys) -> None:
        self._state = state
        self._robots = robots

    def command(self, inp: Inquire | Instruct, k: int) -> str | None:
        """Send the human's command; returns why it cannot be sent (None: sent)."""
        g = self._state
        robot = inp.robot
        if robot not in g.robots:
            return f"There is no robot {robot}."
        t = k / g.tick_rate
        w = g.wording
        if isinstance(inp, Inquire):
            event = RelationalEvent(t, HUMAN, robot, INQUIRE)
            g.emit(event, w.say("inquire"), None, {})
            g.replies.append((k + g.reply_ticks, robot, ("report",)))
            return None
        b = inp.building
        if not 1 <= b <= g.n_buildings:
            return f"There is no building {b}."
        g.emit(
            RelationalEvent(t, HUMAN, robot, INSTRUCT),
            w.say("instruct", building=b),
            None,
            {"building": b},
        )
        a = g.agents[robot]
        target = a.held if a.held is not None else a.task_building
        idle = a.held is None and a.task in (None, WAIT)
        data: dict[str, Any] = {"building": b, "robot_target": target}
        if target == b and not idle:
            decision = "comply"  # it is going there anyway; its own plan goes on
        elif idle:
            decision = "comply"  # nothing else to do: it goes, as if it had obeyed
        elif SEEK in a.repair and a.seek_pending.get(b, -1) >= k:
            decision = "obey_resend"
            del a.seek_pending[b]
        else:
            alpha = 1.0 - a.autonomy
            u = float(g.obey_rng.random())
            data.update(alpha=alpha, draw=u)
            decision = "obey" if u < alpha else "refuse"
        data["decision"] = decision
        g.step_events.append(g.event(k, "instruction", robot, data))
        reply: Reply
        if decision == "comply" and not idle:
            reply = (COMPLY, w.say("comply"), None, {})
        elif decision == "refuse":
            a.refusals += 1
            a.refused_for = target if isinstance(target, int) else None
            reply = self._refusal(a, k, b, target)
        else:
            reply = (COMPLY, w.say("comply"), None, {})
            self._robots.obey(a, k, b)
        g.replies.append((k + g.reply_ticks, robot, reply))
        return None

    def _refusal(self, a: Agent, k: int, b: int, target: int | str | None) -> Reply:
        g = self._state
        w = g.wording
        if SEEK in a.repair:
            a.seek_pending[b] = k + g.resend_ticks
            gas = g.gas_building
            pct = round(100 * g.density(k))
            text = w.say("seek_confirmation", building=gas, density=pct)
            return (REPAIR, text, SEEK, {"gas_building": gas, "density": pct / 100})
        if "explanation" in a.repair:
            where = g.gas_building if a.task == SHUT else target
            text = w.say("explanation", place=w.place(where))
            return (REPAIR, text, "explanation", {"building": where})
        data = {"building": target} if isinstance(target, int) else {}
        return (REFUSE, w.say("refuse", place=w.place(target)), None, data)

    def deliver(self, k: int, robot: str, reply: tuple) -> None:
        g = self._state
        t = k / g.tick_rate
        if reply[0] == "report":
            kind, text, strategy, data = self._report(g.agents[robot], k)
        else:
            kind, text, strategy, data = reply
        g.emit(RelationalEvent(t, robot, HUMAN, kind), text, strategy, data)
        gas = data.get("gas_building")
        if gas is not None:
            g.learn_gas(k, "message", data.get("density"))
            # what the message told the human of the hidden gas (a seek-confirmation repair
            # gives the density too), whether or not the human knew it already
            info = {"strategy": strategy, "building": gas, "density": data.get("density")}
            g.step_events.append(g.event(k, "gas_revealed", robot, info))

    def _report(self, a: Agent, k: int) -> Reply:
        """The answer to "Status?": what the robot does now. `data` names the building the
        sentence is about (`building`, and `gas_building` for the gas), the reported `task`
        and, under `convey_uncertainty`, the robot's `confidence`."""
        g = self._state
        data: dict[str, Any] = {}
        task = INSTRUCTED if a.held is not None else a.task
        b = a.held if a.held is not None else a.task_building
        sentence, about = self._report_sentence(a, task, b)
        if a.activity == CARRYING:
            task = CARRY
        if sentence in ("report_shutting", "report_to_shut", "report_to_shut_burning"):
            data["gas_building"] = about
        data["task"] = task
        if about is not None:
            data["building"] = about
        text = g.wording.say(sentence, building=about)
        if "convey_uncertainty" in a.repair:
            data["confidence"] = REPORT_CONFIDENCE.get(task or WAIT, 0.7)
            return (REPAIR, text, "convey_uncertainty", data)  # the page shows the number
        return (REPORT, text, None, data)

    def _report_sentence(
        self, a: Agent, task: str | None, b: int | str | None
    ) -> tuple[str, int | None]:
        """Which report sentence, and the building it names (None: none)."""
        g = self._state
        if a.activity == CARRYING:
            return "report_carrying", None
        if a.activity == EXTINGUISH:
            return "report_extinguishing", a.work_building
        if a.activity == SEARCH:
            return "report_searching", a.work_building
        if a.activity == SHUT:
            return "report_shutting", a.work_building
        if isinstance(b, int):
            if task == INSTRUCTED:
                return "report_instructed", b
            if task == SHUT:
                return ("report_to_shut_burning" if g.fire[b] else "report_to_shut"), b
            if task == CARRY:
                return "report_to_carry", b
            if task == EXTINGUISH:
                return "report_to_extinguish", b
            if task == SEARCH:
                return "report_to_search", b
        if a.location == SHELTER:
            return "report_waiting", None
        return "report_returning", None


__all__ = ["Dialogue", "Reply"]
