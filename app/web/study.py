"""Participant pages of the study (SPEC §5): entry link, one URL per page, forms, trials.

- ``GET /study?PROLIFIC_PID=..&STUDY_ID=..&SESSION_ID=..`` — the link to share: the consent
  page (stores nothing), or the page of the participant of this PROLIFIC_PID.
- ``POST /study?..`` — the consent form: the participant is created with their consent.
- ``GET /p/{code}`` — redirects to where participant `code` should be.
- ``GET /p/{code}/{position}/{slug}`` — the page, if it is the current one; any other is
  redirected to the current one (oTree's `_url_i_should_be_on`).
- ``POST /p/{code}/{position}/{slug}`` — the page's form. For another page: 409 and nothing
  changes; an out-of-range or missing answer: 422, the page again with the errors, nothing saved.

Trial pages (practice, main) show ``play.html`` for a trial created on the first visit; the
page moves on when the participant comes back after the trial ended (the
result screen's Continue link is ``/p/{code}``).

The routes live in :mod:`app.web.study_entry` (the link and consent) and
:mod:`app.web.study_participant` (a participant's pages); what they share in
:mod:`app.web.study_common`.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, FastAPI

from app.study.protocol import Protocol, ProtocolError, load_protocol
from app.web import study_entry, study_participant

router = APIRouter()
router.include_router(study_entry.router)
router.include_router(study_participant.router)


def apply_protocol(settings: Any) -> Any:
    """The server settings with the protocol's live knobs (explicit server flags win).

    Loads the protocol (``settings.protocol`` or the default) now, so a bad file stops the
    server before it starts, with file, line and reason.
    """
    from app.live.settings import LiveSettings

    try:
        protocol = load_protocol(settings.protocol)
    except ProtocolError as exc:  # the server must not start on a bad file: say where and why
        raise SystemExit(f"sartrust serve: {exc}") from None
    merged = protocol.live.model_dump()
    for key in settings.live.model_fields_set:  # set by an environment variable or a CLI flag
        merged[key] = getattr(settings.live, key)
    return settings.model_copy(update={"live": LiveSettings.model_validate(merged)})


def install(app: FastAPI, protocol: Protocol | None = None) -> None:
    """Register the study router and its protocol on `app`."""
    settings = app.state.settings
    if protocol is None:
        protocol = load_protocol(settings.protocol)
    app.state.protocol = protocol
    app.include_router(router)


__all__ = ["apply_protocol", "install", "router"]
