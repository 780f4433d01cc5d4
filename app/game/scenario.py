"""Scenario generation (SPEC §1 "World"): a pure function of the seed and the settings.

One `numpy.random.SeedSequence(seed)` is split into a child stream per concern (placement,
fire, victims, gas), so changing how one concern draws never shifts the others. Positions are
the centres of axis-aligned squares; the shelter is placed like a building. Buildings are
numbered 1…n in placement order; the shelter is the target ``"shelter"``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.constants import SeedStream
from app.game.settings import GameSettings
from app.game.types import SHELTER

# spawn keys of the child streams of a seed; the engine and scripted human use others
_PLACEMENT, _FIRE, _VICTIMS, _GAS = (
    SeedStream.PLACEMENT,
    SeedStream.FIRE,
    SeedStream.VICTIMS,
    SeedStream.GAS,
)
_MAX_PLACEMENT_ATTEMPTS = 10_000


@dataclass(frozen=True, slots=True)
class Victim:
    id: int
    building: int
    injured: bool


@dataclass(frozen=True, slots=True)
class Building:
    id: int
    x: float
    y: float
    fire: bool
    victims: tuple[int, ...]  # victim ids


@dataclass(frozen=True, slots=True)
class Scenario:
    seed: int
    shelter: tuple[float, float]
    buildings: tuple[Building, ...]
    victims: tuple[Victim, ...]
    gas_building: int
    explosion_time: float  # s from trial start at which the density reaches 1.0

    def building(self, building_id: int) -> Building:
        return self.buildings[building_id - 1]

    def to_dict(self) -> dict:
        return {
            "seed": self.seed,
            "shelter": {"x": self.shelter[0], "y": self.shelter[1]},
            "buildings": [
                {"id": b.id, "x": b.x, "y": b.y, "fire": b.fire, "victims": list(b.victims)}
                for b in self.buildings
            ],
            "victims": [
                {"id": v.id, "building": v.building, "injured": v.injured} for v in self.victims
            ],
            "gas_building": self.gas_building,
            "explosion_time": self.explosion_time,
        }


def child_rng(seed: int, key: int) -> np.random.Generator:
    """The generator of stream `key` of `seed` (stable across numpy versions' spawn order)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(key),)))


def _place(rng: np.random.Generator, settings: GameSettings) -> list[tuple[float, float]]:
    """n+1 centres (shelter first) of squares whose edges are at least `building_gap` apart."""
    half = settings.building_size / 2
    low, high = half, settings.map_size - half
    # Chebyshev distance of centres >= size + gap keeps the squares `gap` apart on some axis.
    min_sep = settings.building_size + settings.building_gap
    centres: list[tuple[float, float]] = []
    attempts = 0
    while len(centres) < settings.n_buildings + 1:
        attempts += 1
        if attempts > _MAX_PLACEMENT_ATTEMPTS:  # start over: a bad early choice can box us in
            centres.clear()
            attempts = 0
        x, y = (round(float(v), 2) for v in rng.uniform(low, high, size=2))
        if all(max(abs(x - cx), abs(y - cy)) >= min_sep for cx, cy in centres):
            centres.append((x, y))
    return centres


def generate_scenario(seed: int, settings: GameSettings) -> Scenario:
    """The scenario of `seed`: placement, fires, victims, gas building and explosion time."""
    seed = int(seed)
    centres = _place(child_rng(seed, _PLACEMENT), settings)
    n = settings.n_buildings

    fire_rng = child_rng(seed, _FIRE)
    n_fires = int(fire_rng.integers(settings.fires_min, settings.fires_max + 1))
    burning = {int(b) + 1 for b in fire_rng.choice(n, size=n_fires, replace=False)}

    victim_rng = child_rng(seed, _VICTIMS)
    n_injured = int(victim_rng.integers(settings.injured_min, settings.injured_max + 1))
    n_uninjured = int(victim_rng.integers(settings.uninjured_min, settings.uninjured_max + 1))
    load = [0] * n
    victims: list[Victim] = []
    for k in range(n_injured + n_uninjured):
        free = [b for b in range(n) if load[b] < settings.max_victims_per_building]
        b = free[int(victim_rng.integers(len(free)))]
        load[b] += 1
        victims.append(Victim(id=k + 1, building=b + 1, injured=k < n_injured))

    gas_rng = child_rng(seed, _GAS)
    gas_building = int(gas_rng.integers(n)) + 1
    explosion_time = round(
        float(gas_rng.uniform(settings.explosion_time_min, settings.explosion_time_max)), 3
    )

    buildings = tuple(
        Building(
            id=b + 1,
            x=centres[b + 1][0],
            y=centres[b + 1][1],
            fire=(b + 1) in burning,
            victims=tuple(v.id for v in victims if v.building == b + 1),
        )
        for b in range(n)
    )
    return Scenario(
        seed=seed,
        shelter=centres[0],
        buildings=buildings,
        victims=tuple(victims),
        gas_building=gas_building,
        explosion_time=explosion_time,
    )


__all__ = ["SHELTER", "Building", "Scenario", "Victim", "child_rng", "generate_scenario"]
