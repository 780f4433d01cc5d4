"""The building states stay apart in colour for the common colour-vision deficiencies.

Dichromacy simulated with the matrices of Machado, Oliveira & Fernandes (2009, severity 1.0)
on linear sRGB; the distance is CIELAB ΔE*76 (D65). The map's colours (`static/js/map.js`)
and the legend's and move buttons' swatches (`static/css/play.css`) must be the same, and
each state also has its own symbol on the map (checked in tests/browser/test_map_layout.py).
"""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
STATES = ("unknown", "fire", "victims", "resolved")
MIN_DELTA_E = 20.0

MACHADO = {
    "protanopia": [[0.152286, 1.052583, -0.204868], [0.114503, 0.786281, 0.099216],
                   [-0.003882, -0.048116, 1.051998]],
    "deuteranopia": [[0.367322, 0.860646, -0.227968], [0.280085, 0.672501, 0.047413],
                     [-0.011820, 0.042940, 0.968881]],
    "tritanopia": [[1.255528, -0.076749, -0.178779], [-0.078411, 0.930809, 0.147602],
                   [0.004733, 0.691367, 0.303900]],
    "typical": np.eye(3).tolist(),
}  # fmt: skip


def map_colours() -> dict[str, str]:
    text = (ROOT / "static/js/map.js").read_text()
    block = text[text.index("export const COLORS") :]
    block = block[: block.index("};")]
    return {k: re.search(rf'\b{k}: "(#[0-9a-f]{{6}})"', block).group(1) for k in STATES}


def linear(hex_colour: str) -> np.ndarray:
    c = np.array([int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)]) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def lab(rgb_linear: np.ndarray) -> np.ndarray:
    xyz = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722],
                    [0.0193, 0.1192, 0.9505]]) @ rgb_linear  # fmt: skip
    xyz = xyz / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > 0.008856, np.cbrt(xyz), 7.787 * xyz + 16 / 116)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


def test_lab_reference_values():
    assert np.allclose(lab(linear("#ffffff")), [100, 0, 0], atol=0.05)
    assert np.allclose(lab(linear("#ff0000")), [53.24, 80.09, 67.20], atol=0.1)


@pytest.mark.parametrize("vision", sorted(MACHADO))
def test_building_states_are_apart_under_each_deficiency(vision):
    m = np.array(MACHADO[vision])
    colours = map_colours()
    seen = {k: lab(np.clip(m @ linear(v), 0, 1)) for k, v in colours.items()}
    for a, b in itertools.combinations(STATES, 2):
        delta = float(np.linalg.norm(seen[a] - seen[b]))
        assert delta >= MIN_DELTA_E, f"{vision}: {a} and {b} only ΔE {delta:.1f} apart"


def test_the_old_palette_would_fail():
    """The check can fail: the former red/green pair is nearly one colour for protanopia."""
    m = np.array(MACHADO["protanopia"])
    fire, green = (lab(np.clip(m @ linear(c), 0, 1)) for c in ("#e0452b", "#2f8a4c"))
    assert np.linalg.norm(fire - green) < MIN_DELTA_E


def test_legend_and_buttons_use_the_map_colours():
    css = (ROOT / "static/css/play.css").read_text()
    colours = map_colours()
    for state in STATES:
        rule = re.search(rf"\.sw-{state} \{{[^}}]*\}}", css).group(0)
        assert colours[state] in rule, (state, rule)
        selector = r"\.sw-mini" if state == "unknown" else rf'data-status="{state}"\] \.sw-mini'
        button = re.search(selector + r" \{[^}]*\}", css)  # unknown: the default
        assert button and colours[state] in button.group(0), state
