"""``round(x, 3)`` and ``round(x, 4)`` of a float, the same double, several times as fast.

The view rounds the moving agents' positions, the time left and each activity's progress every
tick. CPython's ``round(x, n)`` writes the decimal digits of ``x`` and parses them back (some
0.2-0.8 µs a call); these functions take the nearest integer of ``x * 10**n`` instead and divide
it by ``10**n``, which is the same double whenever that integer is the one ``round`` finds:

- ``y = x * 10**n`` is within half a unit in the last place of the exact product, under 1e-6
  for ``y < 2**32``; so when ``y`` is more than 1e-4 from a half-way point, the exact product
  rounds to the same integer ``r`` as ``y`` (no tie to break);
- ``r / 10**n`` (``r`` and ``10**n`` exact doubles) is the double nearest to the decimal
  ``r·10**-n``, which is what ``round`` returns (it parses those digits, correctly rounded).

Every other value (near a half-way point, at most 0.5 / 10**n, negative, huge, not finite)
goes to ``round`` itself, so the result is ``round``'s for every float, the sign of a zero
included. For floats only: ``round`` of an int is an int.
"""

from __future__ import annotations

from collections.abc import Callable

_LIMIT = 4294967296.0  # 2**32: the product's rounding error stays under 1e-6 below it
_MARGIN = 0.4999  # the product's distance from its nearest integer, for the fast answer


def _rounder(digits: int) -> Callable[[float], float]:
    """``round(x, digits)`` for floats, by the nearest integer of ``x * 10**digits``."""
    scale = 10.0**digits

    def rounded(x: float) -> float:
        y = x * scale
        if 0.5 < y < _LIMIT:
            r = int(y + 0.5)
            d = y - r
            if -_MARGIN < d < _MARGIN:
                return r / scale
        return round(x, digits)

    rounded.__doc__ = f"``round(x, {digits})`` of the float ``x``, the same double."
    return rounded


round3 = _rounder(3)
round4 = _rounder(4)


__all__ = ["round3", "round4"]
