"""Crowd variation: which asset each character wears and how tall it is, deterministic per seed."""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from ..motion.skeleton import Skeleton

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


def character_sizes(source: Skeleton, targets: Sequence[Skeleton], assignment: np.ndarray, heights: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per character, its body against ``source``'s (the library skeleton): (size, legs, torso) (n,) each.

    ``size`` is the standing height ratio (the torso capsule's radius and the
    reach the retarget measures with), ``legs`` the hips height ratio,
    ``torso`` the hips-to-neck ratio, each of asset ``targets[assignment[i]]``
    times the character's height factor ``heights[i]``: what the composer
    needs to know before it composes (:class:`usdinteract.compose.spatial.BodyScales`).
    """
    from .transfer import Retargeter

    per = np.array([(rt.body_scale, rt.leg_scale, rt.alignment.torso_scale)
                    for rt in (Retargeter(source, t) for t in targets)]).reshape(-1, 3)
    h = np.asarray(heights, float)
    k = per[np.asarray(assignment, np.int64)]
    return k[:, 0] * h, k[:, 1] * h, k[:, 2] * h


_INDEX = re.compile(r"char_(\d+)$")


def character_index(name: str) -> int | None:
    """The composer's index of a scene character named ``name`` (``char_0042`` -> 42, hero mode's ``hero`` -> 0),
    None for another name."""
    if name == "hero":
        return 0
    m = _INDEX.match(name)
    return int(m.group(1)) if m else None


__all__ = ["character_heights", "character_index", "character_sizes", "choose_assets"]
