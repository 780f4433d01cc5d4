"""The TrialController hook: windows, autonomy/repair changes and trust windows, durably."""

from __future__ import annotations

import json

import pytest

from app.live.rooms.controller import WindowedController
from tests.live.conftest import call, recv_until, send_input


class StepDown(WindowedController):
    """Each window: record a posterior, lower R1's autonomy by 0.1; repair from window 2."""

    def __init__(self, config):
        super().__init__(window=config.get("window", 1.0))
        self.starts = 0
        self.windows = []

    def on_start(self, ctx):
        self.starts += 1

    def on_window(self, ctx, k, t_start, t_end, events):
        self.windows.append((k, t_start, t_end, [e.type for e in events]))
        level = max(0.0, 0.9 - 0.1 * k)
        ctx.set_autonomy("R1", level)
        if k == 2:
            ctx.set_repair("R1", ["explanation"])
        ctx.record_window(
            robot="R1", window=k, t_start=t_start, t_end=t_end,
            posterior=[1 / 11] * 11, level=level, data={"n_events": len(events)},
        )  # fmt: skip


def test_controller_changes_autonomy_each_window_and_stores_windows(client, query):
    manager = client.app.state.live
    manager.controllers.register("test.step_down", StepDown)
    room = call(
        client, manager.trials.create_trial, seed=4, autonomy={"R1": 0.9, "R2": 0.5},
        controller="test.step_down", controller_config={"window": 1.0}, kind="main",
    )  # fmt: skip
    with client.websocket_connect(f"/ws/trial/{room.token}") as ws:
        recv_until(ws, lambda m: m["type"] == "state")
        send_input(ws, 1, {"kind": "inquire", "robot": "R1"})
        recv_until(ws, lambda m: m["type"] == "tick" and m["tick"] >= 35)
    controller = room.controller
    assert controller.starts == 1
    k1 = controller.windows[0]
    assert k1[:3] == (1, 0.0, 1.0) and k1[3] == ["inquire"]  # the inquiry at t=0.1 is in window 1
    assert controller.windows[1][3] == ["report"]  # the reply, 1 s later, in window 2
    tid = room.trial_id
    changes = query(
        "select tick, robot, level, repair, source from autonomy_changes where trial_id = :i"
        " order by id",
        i=tid,
    )
    assert changes[0][4] == "initial" and changes[1][4] == "initial"
    # window 1 closes after tick 10; its autonomy change applies (and is logged) at tick 11
    assert changes[2] == (11, "R1", 0.8, None, "controller")
    assert (21, "R1", None, json.dumps(["explanation"]), "controller") in [
        (c[0], c[1], c[2], c[3], c[4]) for c in changes
    ]
    assert room.game.autonomy["R1"] <= 0.7
    inputs = query(
        "select tick, source, kind, seq from trial_inputs where trial_id = :i order by id", i=tid
    )
    assert (11, "controller", "set_autonomy", None) in inputs
    windows = query(
        'select "window", t_start, t_end, level, tick from trust_windows where trial_id = :i'
        ' order by "window"',
        i=tid,
    )
    assert windows[:2] == [(1, 0.0, 1.0, 0.8, 10), (2, 1.0, 2.0, 0.7, 20)]


def test_a_registry_builds_only_the_controllers_it_was_given():
    from app.live.rooms.controller import ControllerRegistry, NullController
    from app.study import controller as study_controller

    registry = ControllerRegistry()  # importing the study's controller registered nothing
    assert registry.names() == ["none"]
    assert isinstance(registry.make(None), NullController)
    with pytest.raises(KeyError, match="unknown trial controller 'study'"):
        registry.make(study_controller.NAME, {})
    registry.register("test.step_down", StepDown)
    assert registry.make("test.step_down", {"window": 2.0}).window == 2.0
