"""The console's data out: a study's export (zip) and its analysis report, made in the server
process, one at a time, in a thread of their own (never on the event loop).

Each is a :class:`Job`: the console page starts one, polls its progress (the step, rows
written of the current file) and fetches its result when it is done. Each reads ONE read
transaction (:func:`app.data.export.run.snapshot`), so what it shows is of one instant while
trials run. A job's failure says which it was, with the HTTP status the console answers:

- 404 ``no study ...``: no participant belongs to the study;
- 503 ``the database cannot be read now ...``: the database refused or dropped the read
  (server down or restarting, connection lost, locked, I/O error); nothing was made, the same
  request succeeds once the database is back;
- 409 the database has an older schema (``sartrust db upgrade``);
- 500 anything else (a bug; logged with its traceback).

The study is only ever a value (never a command-line argument or a path): any name works.
Results are files in a temporary folder, deleted :data:`KEEP` seconds after the job ended, or
when the server stops.
"""

from __future__ import annotations

import asyncio
import logging
import secrets
import shutil
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.exc import DBAPIError, InterfaceError, OperationalError, SQLAlchemyError

from app.console.studies import StudyRecord
from app.data.export.writers import Progress
from app.data.state_machine import StateMachine

log = logging.getLogger(__name__)

KINDS = ("export", "report")
KEEP = 600.0  # s a finished job's result is kept for its download
MAX_WAITING = 4  # jobs queued or running at once; one more is refused (429)
STORAGE_MESSAGE = (
    "the database cannot be read now ({why}); nothing was made. Everything saved is kept: "
    "try again in a minute, once the database is back"
)


class JobRefused(Exception):
    """A job that cannot start (unknown kind, too many waiting): ``status`` and a sentence."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


#: a job waits, runs, and ends done or failed
JOB_MACHINE = StateMachine(
    "data job",
    {
        "queued": frozenset({"running"}),
        "running": frozenset({"done", "failed"}),
        "done": frozenset(),
        "failed": frozenset(),
    },
)


@dataclass
class Job:
    id: str
    kind: str  # "export" | "report"
    study: str
    owner: int  # the account that started it
    state: str = "queued"  # queued, running, done, failed
    step: str = "waiting for the job before it"
    file: str | None = None  # the file being written (export)
    done: int = 0  # its rows written so far
    total: int | None = None  # its rows in all, when known
    files_done: int = 0  # files written in full
    status: int = 200  # the HTTP status of its result (or of its failure)
    error: str | None = None
    result: Path | None = None
    folder: Path | None = None
    ended: float | None = None  # monotonic
    future: Future[None] | None = field(default=None, repr=False)

    def move_to(self, state: str) -> None:
        """Set the state, checked by :data:`JOB_MACHINE` (an illegal move is an
        :class:`~app.data.state_machine.IllegalTransition` and changes nothing)."""
        JOB_MACHINE.check(self.state, state, f"data job {self.id}")
        self.state = state

    @property
    def filename(self) -> str:
        return f"{safe_name(self.study)}-export.zip" if self.kind == "export" else "report.html"

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "kind": self.kind,
            "study": self.study,
            "state": self.state,
            "step": self.step,
            "file": self.file,
            "done": self.done,
            "total": self.total,
            "files_done": self.files_done,
            "status": self.status,
            "error": self.error,
            "url": f"/console/data-jobs/{self.id}",
            "result": f"/console/data-jobs/{self.id}/result" if self.state == "done" else None,
        }


class JobProgress(Progress):
    """The export's progress (file, rows written) kept on its job for the page to poll."""

    def __init__(self, job: Job) -> None:
        super().__init__(quiet=True)
        self.job = job

    def update(self, name: str, done: int, total: int | None, *, final: bool = False) -> None:
        job = self.job
        job.step, job.file, job.done, job.total = f"writing {name}", name, done, total
        if final:
            job.files_done += 1


def safe_name(study: str) -> str:
    """`study` as a file name's part (the zip's name; the study itself is never a path)."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "-" for ch in study).strip(".") or "study"


def unavailable(exc: BaseException) -> str | None:
    """Why `exc` means the database cannot be read now (in a few words), or None when it is
    another error (a bug)."""
    from app.data.db import storage_failure

    why = storage_failure(exc)
    if why is not None:
        return why
    if isinstance(exc, OperationalError | InterfaceError) or (
        isinstance(exc, DBAPIError) and exc.connection_invalidated
    ):
        orig = getattr(exc, "orig", None) or exc
        return (str(orig).strip().splitlines() or [exc.__class__.__name__])[0]
    return None


def protocols_of(records: list[StudyRecord]) -> tuple[dict[str, Any], dict[str, str]]:
    """({study name: Protocol}, {study name: its text}) of the study records, and the default
    protocol's for data of a study without a record (as ``sartrust export`` knows them)."""
    from app.study.protocol import default_protocol

    default = default_protocol()
    protocols: dict[str, Any] = {default.name: default}
    texts: dict[str, str] = {}
    for record in records:
        protocols[record.name] = record.protocol()
        texts[record.name] = record.protocol_text
    return protocols, texts


class DataJobs:
    """The jobs of one server process and the one thread that runs them in turn."""

    def __init__(
        self, engine: Engine, records: Callable[[], list[StudyRecord]], *, keep: float = KEEP
    ) -> None:
        self.engine = engine
        self.records = records  # the study records now (called on the event loop)
        self.keep = keep
        self.jobs: dict[str, Job] = {}
        self._executor: ThreadPoolExecutor | None = None

    def _pool(self) -> ThreadPoolExecutor:
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sartrust-export")
        return self._executor

    # -- on the event loop --------------------------------------------------------------------
    def start(self, kind: str, study: str, owner: int) -> Job:
        """A job making `kind` of `study` for `owner`: the same one again while it is waiting
        or running (a second click), else a new one queued behind the others."""
        if kind not in KINDS:
            raise JobRefused(422, f"unknown kind {kind!r} (export or report)")
        self.forget_old()
        for job in self.jobs.values():
            if (job.kind, job.study, job.owner) == (kind, study, owner) and job.ended is None:
                return job
        waiting = sum(1 for job in self.jobs.values() if job.ended is None)
        if waiting >= MAX_WAITING:
            raise JobRefused(
                429, f"{waiting} exports or reports are being made: try again when one is done"
            )
        job = Job(secrets.token_urlsafe(16), kind, study, owner)
        self.jobs[job.id] = job
        job.future = self._pool().submit(self._run, job, self.records())
        return job

    def get(self, job_id: str, owner: int) -> Job | None:
        self.forget_old()
        job = self.jobs.get(job_id)
        return job if job is not None and job.owner == owner else None

    async def wait(self, job: Job) -> Job:
        assert job.future is not None
        await asyncio.wrap_future(job.future)
        return job

    def forget_old(self) -> None:
        now = time.monotonic()
        for job in list(self.jobs.values()):
            if job.ended is not None and now - job.ended > self.keep:
                self._drop(job)

    def _drop(self, job: Job) -> None:
        self.jobs.pop(job.id, None)
        if job.folder is not None:
            shutil.rmtree(job.folder, ignore_errors=True)

    def close(self) -> None:
        """Stop: the job running finishes, the queued ones are dropped, every file removed."""
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None
        for job in list(self.jobs.values()):
            self._drop(job)

    # -- in the jobs' thread ------------------------------------------------------------------
    def _run(self, job: Job, records: list[StudyRecord]) -> None:
        job.move_to("running")
        job.step = "reading the database"
        job.folder = Path(tempfile.mkdtemp(prefix=f"sartrust-{job.kind}-"))
        try:
            protocols, texts = protocols_of(records)
            if job.kind == "export":
                self._export(job, protocols, texts)
            else:
                self._report(job, protocols)
        except BaseException as exc:  # every failure is told to the page
            job.status, job.error = self._failure(job, exc)
            job.move_to("failed")
            job.step = "failed"
            shutil.rmtree(job.folder, ignore_errors=True)
            job.folder = None
        else:
            job.move_to("done")
            job.step = "done"
        finally:
            job.ended = time.monotonic()

    def _export(self, job: Job, protocols: dict[str, Any], texts: dict[str, str]) -> None:
        from app.data.export.run import export

        assert job.folder is not None
        folder = job.folder / f"{safe_name(job.study)}-export"
        result = export(
            self.engine,
            folder,
            study=job.study,
            make_zip=True,
            protocols=protocols,
            protocol_texts=texts,
            progress=JobProgress(job),
        )
        shutil.rmtree(folder, ignore_errors=True)  # the zip holds it
        job.result = result.zip_path

    def _report(self, job: Job, protocols: dict[str, Any]) -> None:
        from app.analysis.data import from_engine
        from app.analysis.report import write_report
        from app.analysis.study import analyse

        assert job.folder is not None
        data = from_engine(self.engine, study=job.study, protocols=protocols)
        job.step = "fitting the models"
        results = analyse(data)
        job.step = "drawing the figures"
        # drawn here, not in forked workers (analyse_and_draw): forking a server that runs
        # threads can leave a child holding a lock no thread will release
        job.result = write_report(data, results, job.folder / "report")

    def _failure(self, job: Job, exc: BaseException) -> tuple[int, str]:
        from app.analysis.data import AnalysisInputError, UnknownStudy
        from app.data.export.run import ExportError, NoSuchStudy

        if isinstance(exc, NoSuchStudy | UnknownStudy):
            return 404, str(exc)
        if isinstance(exc, SQLAlchemyError):
            why = unavailable(exc)
            if why is not None:
                log.warning("%s of study %r: the database cannot be read: %s", job.kind, job.study,
                            why)  # fmt: skip
                return 503, STORAGE_MESSAGE.format(why=why)
        if isinstance(exc, ExportError | AnalysisInputError):
            return 409, str(exc)
        log.error("%s of study %r failed", job.kind, job.study, exc_info=exc)
        return 500, f"the {job.kind} failed ({exc.__class__.__name__}); the server log has more"


__all__ = [
    "JOB_MACHINE",
    "KINDS",
    "DataJobs",
    "Job",
    "JobProgress",
    "JobRefused",
    "protocols_of",
    "safe_name",
    "unavailable",
]
