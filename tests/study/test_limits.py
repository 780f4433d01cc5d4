"""Bounds on anonymous work: entries per minute and live study trials at once."""

from types import SimpleNamespace

from app.data.models import TrialStatus
from app.study.protocol import parse_protocol
from app.study.service import StudyService


def service(rooms=()):
    protocol = parse_protocol("limits: {max_live_trials: 2, max_entries_per_minute: 3}\n")
    manager = SimpleNamespace(rooms={str(i): r for i, r in enumerate(rooms)})
    return StudyService(protocol, manager)


def test_entries_beyond_the_rate_are_turned_away():
    s = service()
    assert [s.admit() for _ in range(5)] == [True, True, True, False, False]
    s._entries[0] -= 61.0  # a minute later the oldest entry no longer counts
    assert s.admit()


def test_the_study_is_full_at_max_live_trials():
    room = lambda kind, status: SimpleNamespace(kind=kind, status=status)  # noqa: E731
    assert not service([room("main", TrialStatus.RUNNING)]).full()
    assert service([room("main", TrialStatus.RUNNING), room("practice", TrialStatus.PAUSED)]).full()
    ended = [room("main", TrialStatus.ENDED), room("demo", TrialStatus.RUNNING)] * 3
    assert not service([*ended, room("main", TrialStatus.PENDING)]).full()
