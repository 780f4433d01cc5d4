"""The map never hides a building's label or its victim markers under a member's circle.

The page exposes its own layout (`window.__mapLayout`: label, marker and tag boxes and each
member's circle, in canvas pixels); the checks here are geometry on that data, in crowded
scenes (the whole team in one building with three victims, members at the shelter, walking
past labels, a gas tag at the map's top edge) at the three laptop sizes, with the keyboard
shortcuts open and closed. Screenshots go to the `shots` directory.
"""

from __future__ import annotations

import math

import pytest

from tests.browser.conftest import checked_page
from tests.browser.harness import FakeRoom, next_frames, open_page
from tests.browser.test_client import make_view, state

pytestmark = pytest.mark.browser

SIZES = [(1280, 720), (1366, 768), (1920, 1080)]


def crowded_view() -> dict:
    """Six buildings; the team stands together in building 3 (three victims), the gas leak is
    in building 5 at the map's top edge."""
    view = make_view()
    view["buildings"] = [
        {"id": 1, "x": 15.0, "y": 15.0, "fire": True, "searched": False, "victims": None},
        {"id": 2, "x": 85.0, "y": 15.0, "fire": False, "searched": False, "victims": None},
        {
            "id": 3,
            "x": 30.0,
            "y": 70.0,
            "fire": False,
            "searched": True,
            "victims": [
                {"id": 1, "state": "injured"},
                {"id": 2, "state": "treated"},
                {"id": 3, "state": "uninjured"},
            ],
        },
        {"id": 4, "x": 85.0, "y": 85.0, "fire": False, "searched": True, "victims": []},
        {
            "id": 5,
            "x": 55.0,
            "y": 95.0,
            "fire": False,
            "searched": True,
            "victims": [{"id": 4, "state": "delivered"}],
        },
        {
            "id": 6,
            "x": 65.0,
            "y": 40.0,
            "fire": False,
            "searched": True,
            "victims": [{"id": 5, "state": "injured"}, {"id": 6, "state": "injured"}],
        },
    ]
    view["shelter"] = {"x": 50.0, "y": 20.0}
    view["gas"] = {"building": 5, "density": 0.62, "as_of": 30.0, "shut": False, "source": "robot"}
    at = {"x": 30.0, "y": 70.0}
    view["positions"] = {"H": dict(at), "R1": dict(at), "R2": dict(at)}
    view["human"].update(location=3, **at)
    return view


def scenes() -> dict[str, dict]:
    together = crowded_view()
    shelter = crowded_view()
    shelter["positions"] = {n: {"x": 50.0, "y": 20.0} for n in ("H", "R1", "R2")}
    shelter["human"].update(location="shelter", x=50.0, y=20.0)
    split = crowded_view()
    # R1 on building 6's label corner, R2 on its markers, H walking past building 1's label
    split["positions"] = {
        "H": {"x": 11.5, "y": 19.0},
        "R1": {"x": 61.5, "y": 43.5},
        "R2": {"x": 65.0, "y": 36.5},
    }
    split["human"].update(action="moving", target=2, location=None, x=11.5, y=19.0)
    return {"together": together, "shelter": shelter, "split": split}


def overlaps(circle: dict, box: dict, slack: float = 0.5) -> bool:
    nx = max(box["x"], min(circle["x"], box["x"] + box["w"]))
    ny = max(box["y"], min(circle["y"], box["y"] + box["h"]))
    return math.hypot(circle["x"] - nx, circle["y"] - ny) < circle["r"] - slack


def check_layout(layout: dict, *, real: bool = False) -> None:
    """No member's circle over a protected box, none over another, all on the canvas
    (`real`: a real game's layout, not the crowded scene with its known contents)."""
    members = layout["members"]
    assert {m["name"] for m in members} == {"H", "R1", "R2"}
    protected = layout["labels"] + layout["markers"] + layout["tags"] + layout["icons"]
    assert layout["labels"] and len(layout["icons"]) == len(layout["labels"]) - 1  # + shelter
    if not real:
        assert len(layout["markers"]) == 6 and len(layout["tags"]) == 1
    for m in members:
        for item in protected:
            assert not overlaps(m, item["box"]), (m, item)
        assert m["r"] <= m["x"] <= layout["size"] - m["r"]
        assert m["r"] <= m["y"] <= layout["size"] - m["r"]
    for a in members:
        for b in members:
            if a["name"] < b["name"]:
                assert math.hypot(a["x"] - b["x"], a["y"] - b["y"]) >= a["r"] + b["r"] - 0.5
    for item in protected:  # everything protected is on the canvas
        box = item["box"]
        assert box["x"] >= 0 and box["y"] >= 0, item
        assert box["x"] + box["w"] <= layout["size"] and box["y"] + box["h"] <= layout["size"]


def check_page_fits(page, width: int, height: int) -> None:
    """Nothing cut at a laptop size: the legend shows all its text without scrolling, the
    page itself does not scroll, the map keeps a usable size and every panel is on screen."""
    fit = page.evaluate(
        """() => {
          const legend = document.querySelector('.legend');
          const goal = legend.querySelector('.goal').getBoundingClientRect();
          const rect = (sel) => document.querySelector(sel).getBoundingClientRect();
          return {
            legendOverflow: legend.scrollHeight - legend.clientHeight,
            goalBottom: goal.bottom, legendBottom: legend.getBoundingClientRect().bottom,
            pageOverflow: document.documentElement.scrollHeight - innerHeight,
            map: rect('#map').width,
            bottoms: ['.legend', '.side', '.shortcuts', '.map-hint'].map((s) => rect(s).bottom),
            log: rect('.panel-log').height,
          };
        }"""
    )
    assert fit["legendOverflow"] <= 1, fit
    assert fit["goalBottom"] <= fit["legendBottom"], fit
    assert fit["pageOverflow"] <= 1, fit
    assert fit["map"] >= min(width, height) * 0.6, fit
    assert all(b <= height + 0.5 for b in fit["bottoms"]), fit
    assert fit["log"] >= 180, fit


def test_unit_overlap_check_catches_a_covered_label():
    assert overlaps({"x": 10, "y": 10, "r": 5}, {"x": 12, "y": 12, "w": 10, "h": 4})
    assert not overlaps({"x": 10, "y": 10, "r": 5}, {"x": 16, "y": 10, "w": 10, "h": 4})


@pytest.mark.parametrize(("width", "height"), SIZES)
def test_members_never_cover_labels_or_markers(browser, shots, width, height):
    with checked_page(browser, viewport={"width": width, "height": height}) as page:
        room = FakeRoom()
        open_page(page, room)
        page.wait_for_function("() => window.sartrust && window.sartrust.link.isOpen")
        for shortcuts_open in (False, True):
            page.evaluate(
                f"document.getElementById('shortcuts').open = {str(shortcuts_open).lower()}"
            )
            for name, view in scenes().items():
                room.send(state(view))
                page.wait_for_function(
                    "() => window.__mapLayout && window.__mapLayout.members.length === 3"
                    " && window.__mapLayout.tags.length === 1"
                )
                next_frames(page)  # drawn at the new size
                layout = page.evaluate("window.__mapLayout")
                check_layout(layout)
                check_page_fits(page, width, height)
                keys = "open" if shortcuts_open else "closed"
                page.screenshot(path=str(shots / f"map-{name}-{width}x{height}-keys-{keys}.png"))
