"""The character colours every output shares: preview renders, scene materials, library bodies.

The preview renderer and the USD writers colour character ``i`` of a stage
with ``character_colors(n)[i]``, so Blender and Hydra show a crowd in the
colours of ``usdinteract preview``. Pure numpy; no package imports.
"""

from __future__ import annotations

import colorsys

import numpy as np

# sRGB palette: saturated, well separated hues so characters stay apart in a crowd.
PALETTE_SRGB = np.array([
    (231, 76, 60), (52, 132, 228), (88, 196, 72), (241, 183, 36), (163, 92, 220), (28, 196, 196),
    (240, 112, 182), (160, 210, 30), (242, 128, 30), (92, 96, 230), (24, 160, 112), (200, 40, 110),
], dtype=np.float64) / 255.0


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB-encoded colours in [0, 1] to linear (the IEC 61966-2-1 transfer curve)."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def character_colors(n: int, linear: bool = False) -> np.ndarray:
    """(n, 3) distinct character colours in [0, 1], sRGB unless ``linear``.

    The first 12 are a fixed palette; later ones step the hue by the golden
    ratio at alternating value levels (deterministic).
    """
    cols = [PALETTE_SRGB[i] for i in range(min(n, len(PALETTE_SRGB)))]
    for i in range(len(cols), n):
        h = (0.07 + i * 0.618033988749895) % 1.0
        v = (0.92, 0.75, 0.6)[i % 3]
        cols.append(np.array(colorsys.hsv_to_rgb(h, 0.75, v)))
    out = np.array(cols, dtype=np.float64).reshape(n, 3)
    return srgb_to_linear(out) if linear else out


__all__ = ["PALETTE_SRGB", "character_colors", "srgb_to_linear"]
