"""Crowd variation: which asset each character wears and how tall it is, deterministic per seed."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

_HEIGHT_STREAM = 0x4E16  # separate random streams: heights do not change when the asset weights do
_ASSET_STREAM = 0xA55E


def character_heights(count: int, seed: int, height_range: tuple[float, float] | None) -> np.ndarray:
    """(count,) uniform scale per character, drawn uniformly in ``height_range`` (None: all 1)."""
    if height_range is None:
        return np.ones(count)
    lo, hi = (float(v) for v in height_range)
    rng = np.random.default_rng([int(seed), _HEIGHT_STREAM])
    return lo + (hi - lo) * rng.random(count)


def choose_assets(count: int, seed: int, weights: Sequence[float]) -> np.ndarray:
    """(count,) asset index per character: the weights' shares, rounded, then shuffled by the seed.

    Largest-remainder rounding makes the shares exact up to one character
    (a 3:1 weighting of 100 characters gives 75 and 25), and the seeded
    shuffle decides who gets which.
    """
    w = np.asarray(weights, dtype=np.float64)
    if len(w) == 1:
        return np.zeros(count, dtype=np.int64)
    share = w / w.sum() * count
    n = np.floor(share).astype(np.int64)
    rest = count - int(n.sum())
    n[np.argsort(-(share - n), kind="stable")[:rest]] += 1
    out = np.repeat(np.arange(len(w)), n)
    rng = np.random.default_rng([int(seed), _ASSET_STREAM])
    return out[rng.permutation(count)]


__all__ = ["character_heights", "choose_assets"]
