"""Which server process hosts which live trial, when several share one PostgreSQL database.

A worker (one ``sartrust serve`` process) has a row in ``live_workers`` whose ``expires_at`` it
pushes forward every few seconds (its heartbeat). A trial's room lives in exactly one worker:
the one named by the trial's ``trial_leases`` row. A lease is valid while its worker's heartbeat
has not expired; once it has, any worker may take the lease and rebuild the room from the log.
``request`` lets another worker ask the host for something it must do itself: ``handover``
(release the trial when nobody is connected, so the asker can host it) or ``stop:<reason>``
(invalidate the trial, e.g. the participant withdrew). All times are the database's clock.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import DateTime, ForeignKey, Integer, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from app.data.base import Base


class LiveWorker(Base):
    __tablename__ = "live_workers"

    name: Mapped[str] = mapped_column(String(128), primary_key=True)
    host: Mapped[str] = mapped_column(String(255))
    pid: Mapped[int] = mapped_column(Integer)
    started_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    expires_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), index=True)


class TrialLease(Base):
    __tablename__ = "trial_leases"

    trial_id: Mapped[int] = mapped_column(
        ForeignKey("trials.id", ondelete="CASCADE"), primary_key=True
    )
    worker: Mapped[str] = mapped_column(String(128), index=True)
    acquired_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    request: Mapped[str | None] = mapped_column(Text, nullable=True)


__all__ = ["LiveWorker", "TrialLease"]
