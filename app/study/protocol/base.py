"""What every protocol section is built on: frozen models that refuse unknown keys."""

from __future__ import annotations

import re

from pydantic import BaseModel, ConfigDict

#: identifiers in the data (condition and item ids): lower-case, at most 40 characters
IDENT = re.compile(r"^[a-z][a-z0-9_]{0,39}$")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


__all__ = ["IDENT"]
