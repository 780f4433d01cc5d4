"""The console in Debian's chromium against a real server with bots playing.

Log in, create a study from an uploaded protocol, start bots on its link, watch a participant
appear on the monitor and move through pages without a reload, open a live trial and see its
trust plot gain points as windows close, exclude a participant and see the counts change.
Screenshots of the monitor and the trial view are kept (SARTRUST_SHOTS, else a temporary
directory; the test prints where).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.bots.conftest import SHORT
from tests.browser.conftest import console_server, log_in, watch_errors

pytestmark = [pytest.mark.browser, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def server(tmp_path):
    with console_server(tmp_path, name="console-default", time_scale=10.0) as server:
        yield server


# ``server`` before ``open_page``: the pages close before the server stops, which waits for an
# open live view (an event stream) to end
def test_console_end_to_end(server, open_page, tmp_path, shots):
    protocol = tmp_path / "pilot-upload.yaml"
    protocol.write_text(
        SHORT.format(name="pilot-upload", trials=2, limit=60, exp_min=40, exp_max=55, extra="")
    )
    page = open_page(viewport={"width": 1440, "height": 900})
    context = page.context

    # nothing without login: the console redirects to the login page
    page.goto(server.url + "/console")
    assert "/login" in page.url
    log_in(page, server.url)

    # create a study from an uploaded protocol
    page.set_input_files("input[name=protocol_file]", str(protocol))
    page.fill("input[name=target_completers]", "4")
    page.click("[data-new-study] button[type=submit]")
    page.wait_for_url(re.compile(r".*/console/studies/\d+$"))
    link = page.text_content("[data-share-link]")
    assert "/study/pilot-upload?" in link
    page.evaluate("window.__noReload = 1")

    bots_log = tmp_path / "bots.log"
    with open(bots_log, "w") as log:  # the child keeps its own descriptor
        bots = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "bots", "2", "--server", server.url,
             "--link", "/study/pilot-upload", "--seed", "5"],
            cwd=REPO, stdout=log, stderr=log,
        )  # fmt: skip
    try:
        # a participant appears and moves through pages, without a reload
        page.wait_for_selector("[data-participants] tbody tr", timeout=60_000)
        first = page.get_attribute("[data-participants] tbody tr [data-page]", "data-page")
        page.wait_for_function(
            "p => [...document.querySelectorAll('[data-participants] tbody tr [data-page]')]"
            ".some(td => td.dataset.page !== p)",
            arg=first,
            timeout=60_000,
        )
        assert page.evaluate("window.__noReload") == 1
        assert page.text_content('[data-count="active"] b') == "2"

        # a live main-phase trial: open its view, see the trust plot gain points
        page.wait_for_function(
            "() => [...document.querySelectorAll('[data-participants] tbody tr')].some(tr =>"
            " tr.querySelector('[data-page]').dataset.page.startsWith('trial-') &&"
            " tr.querySelector('a[href^=\"/console/trials/\"]'))",
            timeout=90_000,
        )
        page.screenshot(path=str(shots / "console-monitor.png"), full_page=True)
        href = page.evaluate(
            "() => [...document.querySelectorAll('[data-participants] tbody tr')].find(tr =>"
            " tr.querySelector('[data-page]').dataset.page.startsWith('trial-') &&"
            " tr.querySelector('a[href^=\"/console/trials/\"]'))"
            ".querySelector('a[href^=\"/console/trials/\"]').getAttribute('href')"
        )
        watch = watch_errors(context.new_page(), page.js_errors)
        watch.goto(server.url + href)
        watch.wait_for_function("() => document.body.dataset.windows !== undefined")
        before = int(watch.evaluate("document.body.dataset.windows"))
        watch.wait_for_function(
            "n => Number(document.body.dataset.windows) > n", arg=before, timeout=30_000
        )
        points = int(watch.get_attribute('[data-plot="R1"] .uplot', "data-points") or 0)
        assert points >= 1
        # each plot is titled and named by its robot
        for robot in ("R1", "R2"):
            plot = f'[data-plot="{robot}"] .uplot'
            assert watch.text_content(f"{plot} .u-title") == f"{robot}: trust and autonomy"
            assert (
                watch.get_attribute(plot, "aria-label")
                == f"{robot}: trust and autonomy over game time"
            )
        # the first render shows the windows the page was rendered with, before (here: without)
        # the event stream
        still = watch_errors(context.new_page(), page.js_errors)
        still.route("**/console/api/trials/*/events", lambda route: route.abort())
        still.goto(server.url + href)
        still.wait_for_selector('[data-plot="R2"] .uplot')
        initial = still.evaluate(
            "JSON.parse(document.querySelector('[data-trial-initial]').dataset.trialInitial)"
        )
        for robot in ("R1", "R2"):
            mine = sum(w["robot"] == robot for w in initial["windows"])
            assert mine >= 1
            assert still.get_attribute(f'[data-plot="{robot}"] .uplot', "data-points") == str(mine)
        assert still.evaluate("document.body.dataset.windows") == str(len(initial["windows"]))
        assert still.locator("[data-messages] > *").count() == len(initial["messages"])
        still.close()
        assert "Gas leak: building" in watch.text_content("[data-gas-truth]")
        watch.wait_for_timeout(1500)
        watch.screenshot(path=str(shots / "console-trial.png"), full_page=True)

        # exclude a participant: the monitor's counts change
        code = page.get_attribute("[data-participants] tbody tr", "data-code")
        other = context.new_page()
        other.goto(f"{server.url}/console/participants/{code}")
        other.fill("[data-exclude] input[name=reason]", "test exclusion")
        other.click("[data-exclude] button[type=submit]")
        other.wait_for_selector("text=participant excluded")
        page.wait_for_function(
            "() => document.querySelector('[data-count=\"excluded\"] b').textContent === '1'",
            timeout=10_000,
        )
        assert page.evaluate("window.__noReload") == 1
    finally:
        bots.kill()
        bots.wait(10)
    print(f"screenshots in {shots}")
    keep = os.environ.get("SARTRUST_CONSOLE_DOC_SHOTS")
    if keep:  # refresh the pictures of docs/console.md
        for name in ("console-monitor.png", "console-trial.png"):
            shutil.copy(shots / name, Path(keep) / name)


def test_export_and_report_show_their_progress_and_arrive(server, open_page, tmp_path):
    """A study named ``a/b``: the export link shows its progress beside it and the zip
    downloads; the report link shows its progress and then opens the report."""
    import io
    import zipfile

    from app.data.db import make_engine
    from tests.export.synthetic import add_participant, add_trial

    engine = make_engine(f"sqlite:///{server.db}")
    try:
        for p in range(3):
            pid = add_participant(engine, 900 + p, study="a/b")
            for i, condition in enumerate(
                ("baseline", "baseline", "trust_preserved", "trust_preserved"), 1
            ):
                add_trial(engine, pid, i, condition=condition, n_events=20, seed=10 * p + i)
    finally:
        engine.dispose()
    page = open_page(viewport={"width": 1440, "height": 900}, accept_downloads=True)
    log_in(page, server.url)
    row = page.locator('tr[data-study="a/b"]')
    status = row.locator('[data-job-status="export"]')
    assert status.text_content() == ""
    with page.expect_download(timeout=300_000) as got:
        row.locator('a[data-job="export"]').click()
        # the progress appears beside the link (the first answer is "starting")
        page.wait_for_function(
            "el => el.textContent.length > 0", arg=status.element_handle(), timeout=60_000
        )
    download = got.value
    assert download.suggested_filename == "a-b-export.zip"
    with zipfile.ZipFile(io.BytesIO(Path(download.path()).read_bytes())) as z:
        events = z.read("a-b-export/events.csv").decode().splitlines()
    assert len(events) == 1 + 3 * 4 * 20
    page.wait_for_function(
        "el => el.dataset.state === 'done'", arg=status.element_handle(), timeout=60_000
    )
    assert "downloading" in status.text_content()

    report_status = row.locator('[data-job-status="report"]')
    row.locator('a[data-job="report"]').click()
    page.wait_for_function(
        "el => !el.isConnected || el.textContent.length > 0",
        arg=report_status.element_handle(),
        timeout=60_000,
    )
    page.wait_for_url("**/console/data-jobs/*/result", timeout=300_000)
    assert "SARTrust analysis" in page.content()
