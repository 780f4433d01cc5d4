"""What every protocol section is built on: frozen models that refuse unknown keys."""

from __future__ import annotations

import re
from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict

#: identifiers in the data (condition and item ids): lower-case, at most 40 characters
IDENT = re.compile(r"^[a-z][a-z0-9_]{0,39}$")


def _http_url(value: str) -> str:
    if not value.startswith(("https://", "http://")):
        raise ValueError("redirect_url must be an http(s) URL")
    return value


#: where a page sends the participant next (a recruitment site's return link)
RedirectUrl = Annotated[str, AfterValidator(_http_url)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


__all__ = ["IDENT", "RedirectUrl"]
