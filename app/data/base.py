"""The declarative base every table derives from: one metadata with one naming convention.

Both table modules (`app.data.models`, the live trials; `app.data.study_models`, the study)
import their base from here, so neither imports the other. `app.data.schema` gathers them into
the complete metadata that Alembic and the tests compare against.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any, cast

from sqlalchemy import JSON, MetaData, Table
from sqlalchemy.orm import DeclarativeBase

#: constraint and index names, so migrations name them the same on SQLite and PostgreSQL
NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def utcnow() -> datetime:
    """Now, timezone-aware in UTC (every wall-clock column is UTC)."""
    return datetime.now(UTC)


def aware(t: datetime) -> datetime:
    """``t`` as an aware UTC time (SQLite returns naive datetimes for aware columns)."""
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map = {dict[str, Any]: JSON, list[Any]: JSON}  # noqa: RUF012


def table_of(model: type[Base]) -> Table:
    """The table of a mapped class (every class here maps one table, not a join or a select)."""
    return cast(Table, model.__table__)


__all__ = ["NAMING", "Base", "aware", "table_of", "utcnow"]
