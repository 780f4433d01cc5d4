"""Ground truth of synthetic participants: their latent trust per robot per filter window.

A synthetic participant (`app.participants`) knows its own trust in each robot; `sartrust
simulate` and `sartrust bots --db` store it here for every trial it plays, one row per robot and
window of the trust filter's length (SPEC §3 windows `(t_{k-1}, t_k]`), so every simulated study
can measure the filter's accuracy against it. People's trials have no rows. Migration
`0004_latent_trust` creates the table.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import JSON, Float, ForeignKey, Integer, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from app.data.base import Base


class LatentTrustRow(Base):
    """A synthetic participant's latent trust in one robot over one window of one trial."""

    __tablename__ = "latent_trust"
    __table_args__ = (UniqueConstraint("trial_id", "robot", "window"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id"))
    robot: Mapped[str] = mapped_column(String(16))
    window: Mapped[int] = mapped_column(Integer)
    t_start: Mapped[float] = mapped_column(Float)
    t_end: Mapped[float] = mapped_column(Float)
    #: time average of the trust in force on the window's ticks
    trust_mean: Mapped[float] = mapped_column(Float)
    #: the trust in force on the window's last tick
    trust_end: Mapped[float] = mapped_column(Float)
    #: where it comes from (the participant model and its seed)
    data: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)


__all__ = ["LatentTrustRow"]
