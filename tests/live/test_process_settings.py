"""What a server changes in its process is given back when it stops."""

from __future__ import annotations

import asyncio
import gc
import sys

import pytest
from fastapi.testclient import TestClient

from app.live.settings import LiveSettings
from app.web.config import Settings
from app.web.main import create_app


def test_stop_gives_back_the_switch_interval_and_the_gc_thresholds(db_url):
    before = (sys.getswitchinterval(), gc.get_threshold())
    live = LiveSettings(switch_interval=before[0] / 8, gc_tuning=True, writer="thread")
    with TestClient(create_app(Settings(database_url=db_url, live=live))) as client:
        client.portal.call(asyncio.sleep, 0)  # the collector's task has run its first step
        assert sys.getswitchinterval() == pytest.approx(before[0] / 8, rel=1e-3)
        assert gc.get_threshold() == (20_000, 50, 1000)
    assert (sys.getswitchinterval(), gc.get_threshold()) == before
