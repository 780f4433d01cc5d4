"""The console's data out, behind login: a study's export as a zip and its analysis report.

Both are made in the server process by :mod:`app.console.data_jobs` (one at a time, in a thread
of their own, one read transaction each). The console page starts a job
(``POST /console/data-jobs``), polls its progress (``GET /console/data-jobs/{id}``) and fetches
its result (``GET /console/data-jobs/{id}/result``); ``static/js/console/data.js`` does this.
Without the script, ``GET /console/studies/{study}/export.zip`` and ``.../report`` make the same
job and answer with its result when it is done. The study is a value, never an argument: any
name works (``/`` and a leading ``-`` included). An unknown study answers 404, a database that
cannot be read 503 with ``Retry-After``.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Form, HTTPException, Request
from fastapi.responses import (
    FileResponse,
    HTMLResponse,
    JSONResponse,
    RedirectResponse,
    Response,
)

from app.console import roles
from app.console.data_jobs import DataJobs, Job, JobRefused
from app.web.auth import ExperimenterDep
from app.web.routes.console_base import console_router, require

router = console_router()


def _jobs(request: Request) -> DataJobs:
    jobs: DataJobs = request.app.state.data_jobs
    return jobs


def _start(request: Request, kind: str, study: str, owner: int) -> Job:
    try:
        return _jobs(request).start(kind, study, owner)
    except JobRefused as exc:
        headers = {"Retry-After": "30"} if exc.status == 429 else None
        raise HTTPException(exc.status, exc.message, headers=headers) from None


def _result(job: Job) -> Response:
    """The finished job's file; its failure as an error answer."""
    if job.state == "failed":
        headers = {"Retry-After": "60"} if job.status == 503 else None
        raise HTTPException(job.status, job.error, headers=headers)
    if job.state != "done" or job.result is None or not job.result.exists():
        raise HTTPException(409, f"the {job.kind} is not ready yet ({job.step})")
    if job.kind == "export":
        return FileResponse(job.result, media_type="application/zip", filename=job.filename)
    return HTMLResponse(job.result.read_text(encoding="utf-8"))


@router.post("/data-jobs", status_code=202, name="console_start_data_job")
async def start_job(
    request: Request,
    login: ExperimenterDep,
    kind: Annotated[str, Form(max_length=16)],
    study: Annotated[str, Form(min_length=1, max_length=200)],
) -> JSONResponse:
    """Start making a study's export (``kind=export``) or report (``kind=report``): the job,
    whose ``url`` tells its progress."""
    await require(request, login, study, roles.ACT if kind == "export" else roles.WATCH)
    try:
        job = _jobs(request).start(kind, study, login.experimenter_id)
    except JobRefused as exc:
        headers = {"Retry-After": "30"} if exc.status == 429 else None
        return JSONResponse({"detail": exc.message}, status_code=exc.status, headers=headers)
    return JSONResponse(job.to_dict(), status_code=202, headers={"Cache-Control": "no-store"})


NO_JOB = "no such job (a result is kept for 10 minutes)"


def _own(request: Request, login: ExperimenterDep, job_id: str) -> Job:
    job = _jobs(request).get(job_id, login.experimenter_id)
    if job is None:
        raise HTTPException(404, NO_JOB)
    return job


@router.get("/data-jobs/{job_id}", name="console_data_job")
async def job_state(request: Request, login: ExperimenterDep, job_id: str) -> JSONResponse:
    """The job's state (queued, running, done, failed), step and rows written so far."""
    job = _jobs(request).get(job_id, login.experimenter_id)
    if job is None:
        return JSONResponse({"detail": NO_JOB}, status_code=404)
    return JSONResponse(job.to_dict(), headers={"Cache-Control": "no-store"})


@router.get("/data-jobs/{job_id}/result", name="console_data_job_result")
async def job_result(request: Request, login: ExperimenterDep, job_id: str) -> Response:
    """The finished job's zip or report page (409 while it is being made)."""
    return _result(_own(request, login, job_id))


FIGURE_TYPES = {"svg": "image/svg+xml", "pdf": "application/pdf", "png": "image/png"}


@router.get("/data-jobs/{job_id}/figures/{name}", name="console_report_figure")
async def report_figure(
    request: Request, login: ExperimenterDep, job_id: str, name: str
) -> Response:
    """One figure file of a finished report (its page links them as ``figures/NAME.svg``)."""
    job = _own(request, login, job_id)
    stem, _, kind = name.rpartition(".")
    if (
        job.kind != "report"
        or job.state != "done"
        or job.result is None
        or kind not in FIGURE_TYPES
        or not stem.replace("_", "").isalnum()
    ):
        raise HTTPException(404, "no such figure")
    path = job.result.parent / "figures" / name
    if not path.is_file():
        raise HTTPException(404, "no such figure")
    return FileResponse(path, media_type=FIGURE_TYPES[kind])


@router.get("/studies/{study:path}/export.zip", name="console_export")
async def export_zip(request: Request, login: ExperimenterDep, study: str) -> Response:
    """The study's export (CSV, datapackage.json, codebook.md) as one zip, once it is made."""
    await require(request, login, study, roles.ACT)
    job = _start(request, "export", study, login.experimenter_id)
    return _result(await _jobs(request).wait(job))


@router.get("/studies/{study:path}/report", response_class=HTMLResponse, name="console_report")
async def report(request: Request, login: ExperimenterDep, study: str) -> Response:
    """The study's analysis report (one self-contained HTML page), once it is made: a redirect to
    the job's result, where the page's links to its figure files work."""
    await require(request, login, study, roles.WATCH)
    job = _start(request, "report", study, login.experimenter_id)
    job = await _jobs(request).wait(job)
    if job.state == "done":
        return RedirectResponse(f"/console/data-jobs/{job.id}/result", status_code=303)
    return _result(job)


__all__ = ["router"]
