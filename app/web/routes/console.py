"""The experimenter console (all behind login): studies, the live monitor, a trial's live view,
a participant's page, and the actions on them (each logged with who, when and why).

Pages are server-rendered; the monitor and the trial view are fed by server-sent events
(``/console/api/.../events``). One module per part:

- :mod:`~app.web.routes.console_studies`: the list of studies, creating one, its page, status
  and target;
- :mod:`~app.web.routes.console_monitor`: a study's live monitor (snapshot and pushes);
- :mod:`~app.web.routes.console_trials`: one trial (page, record, live updates, ending it);
- :mod:`~app.web.routes.console_participants`: one participant (page, excluding them);
- :mod:`~app.web.routes.console_accounts`: the admin's accounts page (add, remove, reset link);
- :mod:`~app.web.routes.console_base`: what they share.
"""

from __future__ import annotations

from fastapi import APIRouter

from app.web.routes import (
    console_accounts,
    console_monitor,
    console_participants,
    console_studies,
    console_trials,
)

router = APIRouter()
for part in (
    console_studies,
    console_monitor,
    console_trials,
    console_participants,
    console_accounts,
):
    router.include_router(part.router)

__all__ = ["router"]
