"""The console's data out, behind login: a study's export as a zip and its analysis report.

Both run the CLI (``sartrust export`` / ``sartrust analyze``) in a child process on the
server's database, so a large export neither blocks the event loop nor competes with the live
rooms for the interpreter; one at a time per server. An unknown study answers 404.
"""

from __future__ import annotations

import asyncio
import shutil
import sys
import tempfile
from pathlib import Path

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse, HTMLResponse
from starlette.background import BackgroundTask

from app.web.auth import GUARD

router = APIRouter(prefix="/console/studies", tags=["console"], dependencies=[GUARD])

_one_at_a_time = asyncio.Semaphore(1)
TIMEOUT = 1800.0  # s; an export of 10^6 events takes well under a minute


async def _sartrust(request: Request, command: str, study: str, out: Path, *extra: str) -> None:
    settings = request.app.state.settings
    args = [sys.executable, "-m", "app.cli", command, "--db", settings.database_url]
    args += ["--study", study, "--out", str(out), *extra]
    if settings.protocol is not None:
        args += ["--protocol", str(settings.protocol)]
    async with _one_at_a_time:
        proc = await asyncio.create_subprocess_exec(
            *args, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE
        )
        try:
            _, err = await asyncio.wait_for(proc.communicate(), TIMEOUT)
        except TimeoutError:
            proc.kill()
            await proc.wait()
            raise HTTPException(504, f"{command} took longer than {TIMEOUT:.0f} s") from None
    if proc.returncode == 2:
        raise HTTPException(404, err.decode(errors="replace").strip() or f"no study {study!r}")
    if proc.returncode != 0:
        raise HTTPException(500, f"{command} failed (exit {proc.returncode})")


def _safe(study: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "-" for ch in study) or "study"


@router.get("/{study}/export.zip", name="console_export")
async def export_zip(request: Request, study: str) -> FileResponse:
    """The study's `sartrust export` (CSV, datapackage.json, codebook.md) as one zip."""
    tmp = Path(tempfile.mkdtemp(prefix="sartrust-export-"))
    folder = tmp / f"{_safe(study)}-export"
    try:
        await _sartrust(request, "export", study, folder, "--zip", "--quiet")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return FileResponse(
        folder.with_suffix(".zip"),
        media_type="application/zip",
        filename=f"{folder.name}.zip",
        background=BackgroundTask(shutil.rmtree, tmp, ignore_errors=True),
    )


@router.get("/{study}/report", response_class=HTMLResponse, name="console_report")
async def report(request: Request, study: str) -> HTMLResponse:
    """The study's `sartrust analyze` report (one self-contained HTML page)."""
    tmp = Path(tempfile.mkdtemp(prefix="sartrust-report-"))
    try:
        await _sartrust(request, "analyze", study, tmp / "report")
        html = (tmp / "report" / "report.html").read_text(encoding="utf-8")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return HTMLResponse(html)


__all__ = ["router"]
