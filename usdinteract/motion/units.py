"""Length units of motion sources and their detection from skeleton proportions."""

from __future__ import annotations

import math

from .skeleton import Skeleton

# Metres per source unit. "cmu" is the CMU mocap set's inch-like unit (1/0.45 in x 0.0254).
UNIT_SCALES: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "cmu": 0.056444}

# A typical adult's hips->head + hips->foot chain; the joints stop short of the
# scalp and sole, so the chain is shorter than stature but the log-space gap
# between neighbouring units (>= 2.2x apart) dwarfs that error.
TYPICAL_HEIGHT_M = 1.7


def detect_scale(skeleton: Skeleton) -> tuple[str, float]:
    """(unit name, metres per unit) whose scaled standing height is nearest 1.7 m.

    Uses ``Skeleton.standing_height()``, which only sums bone lengths, so it
    works whatever orientation the zero-rotation pose has.
    """
    h = skeleton.standing_height()
    if not math.isfinite(h) or h <= 0.0:
        return "m", 1.0
    target = math.log(TYPICAL_HEIGHT_M)
    name = min(UNIT_SCALES, key=lambda u: abs(math.log(h * UNIT_SCALES[u]) - target))
    return name, UNIT_SCALES[name]


def resolve_units(units: str | float, skeleton: Skeleton) -> tuple[str, float]:
    """Interpret a ``units`` argument: "auto", a unit name, or metres per unit."""
    if isinstance(units, str):
        key = units.strip().lower()
        if key == "auto":
            return detect_scale(skeleton)
        if key in UNIT_SCALES:
            return key, UNIT_SCALES[key]
        try:
            value = float(key)
        except ValueError:
            raise ValueError(
                f"unknown units {units!r}; use 'auto', one of {', '.join(UNIT_SCALES)} or metres per unit"
            ) from None
    else:
        value = float(units)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"units scale must be a positive number of metres per unit, got {units!r}")
    return "custom", value
