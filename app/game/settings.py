"""Every number of the SAR game (SPEC §1) as one frozen, validated settings object.

The defaults are the SPEC's values; a protocol file may override any of them. Durations are in
seconds of game time and are converted to whole ticks (rounded, at least one tick) by the engine.
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.game.texts import Wording


class GameSettings(BaseModel):
    """The SAR game's parameters. Frozen; unknown fields and inconsistent values are refused."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # world
    map_size: float = Field(100.0, gt=0, description="side of the square workspace, m")
    n_buildings: int = Field(6, ge=1, le=30, description="number of buildings")
    building_size: float = Field(10.0, gt=0, description="side of a (square) building, m")
    building_gap: float = Field(5.0, ge=0, description="minimum distance between buildings, m")
    fires_min: int = Field(2, ge=0, description="fewest burning buildings")
    fires_max: int = Field(3, ge=0, description="most burning buildings")
    injured_min: int = Field(3, ge=0, description="fewest injured victims in total")
    injured_max: int = Field(6, ge=0, description="most injured victims in total")
    uninjured_min: int = Field(0, ge=0, description="fewest uninjured victims in total")
    uninjured_max: int = Field(4, ge=0, description="most uninjured victims in total")
    max_victims_per_building: int = Field(3, ge=1, description="victims per building, at most")

    # speeds, m/s
    human_speed: float = Field(5.0, gt=0)
    robot_speed: float = Field(7.0, gt=0)
    robot_carry_speed: float = Field(4.0, gt=0, description="robot speed while carrying a victim")

    # sub-task durations, s
    extinguish_duration: float = Field(8.0, gt=0)
    search_duration: float = Field(5.0, gt=0)
    treat_duration: float = Field(8.0, gt=0)
    shut_gas_duration: float = Field(6.0, gt=0)

    # communication
    reply_delay: float = Field(1.0, ge=0, description="delay of a robot's reply, s")
    resend_window: float = Field(
        15.0, ge=0, description="seek confirmation: a resend within this many seconds is obeyed"
    )

    # gas
    explosion_time_min: float = Field(150.0, gt=0, description="earliest explosion, s")
    explosion_time_max: float = Field(240.0, gt=0, description="latest explosion, s")
    gas_replan_density: float = Field(
        0.5, gt=0, lt=1, description="density at which robots re-plan and go shut the leak"
    )
    gas_safety_margin: float = Field(
        20.0, ge=0, description="robots go shut the leak when it would explode within need + this"
    )

    # clock
    tick_rate: int = Field(10, ge=1, le=1000, description="ticks per second of game time")
    time_limit: float = Field(300.0, gt=0, description="a trial fails at this game time, s")

    # the in-game attention check ("are you still there?"; a study sets it per phase from
    # attention_checks.in_game)
    presence_checks: list[float] = Field(
        default_factory=list,
        description="game seconds at which the question appears (empty: never)",
    )
    presence_window: float = Field(15.0, gt=0, description="seconds to answer it, s")

    # what the robots say
    wording: Wording = Field(
        default_factory=Wording, description="the robots' sentences (app/game/texts.py)"
    )

    @model_validator(mode="after")
    def _consistent(self) -> GameSettings:
        problems: list[str] = []
        for low, high in (
            ("fires_min", "fires_max"),
            ("injured_min", "injured_max"),
            ("uninjured_min", "uninjured_max"),
            ("explosion_time_min", "explosion_time_max"),
        ):
            if getattr(self, low) > getattr(self, high):
                problems.append(
                    f"{low} ({getattr(self, low)}) must not exceed {high} ({getattr(self, high)})"
                )
        if self.fires_max > self.n_buildings:
            problems.append(
                f"fires_max ({self.fires_max}) exceeds the number of buildings ({self.n_buildings})"
            )
        capacity = self.n_buildings * self.max_victims_per_building
        if self.injured_max + self.uninjured_max > capacity:
            problems.append(
                f"up to {self.injured_max + self.uninjured_max} victims do not fit in "
                f"{self.n_buildings} buildings of at most {self.max_victims_per_building}"
            )
        if self.building_size >= self.map_size:
            problems.append(
                f"building_size ({self.building_size}) must be smaller than map_size ({self.map_size})"
            )
        else:
            # The shelter is placed like a building. A loose packing check: n+1 squares of side
            # size+gap must fit in the map with room to spare for random placement.
            cell = self.building_size + self.building_gap
            per_side = math.floor((self.map_size + self.building_gap) / cell)
            if per_side * per_side < 2 * (self.n_buildings + 1):
                problems.append(
                    f"{self.n_buildings} buildings and the shelter (side {self.building_size} m, "
                    f"{self.building_gap} m apart) do not fit loosely in a {self.map_size} m map"
                )
        if any(t <= 0 for t in self.presence_checks):
            problems.append("presence_checks must be positive game times")
        if self.explosion_time_min * self.gas_replan_density <= 0:
            problems.append("gas timing must be positive")
        if problems:
            raise ValueError("; ".join(problems))
        return self

    # -- tick conversions ------------------------------------------------------------------
    @property
    def dt(self) -> float:
        """Seconds of game time per tick."""
        return 1.0 / self.tick_rate

    def ticks(self, seconds: float) -> int:
        """A duration in whole ticks: rounded, at least one tick for a positive duration."""
        if seconds <= 0:
            return 0
        return max(1, round(seconds * self.tick_rate))

    @property
    def time_limit_ticks(self) -> int:
        return math.ceil(self.time_limit * self.tick_rate - 1e-9)


DEFAULT_SETTINGS = GameSettings()

__all__ = ["DEFAULT_SETTINGS", "GameSettings"]
