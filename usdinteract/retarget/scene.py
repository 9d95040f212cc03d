"""A composed scene's characters as a retarget reads them, and the strikes' contacts it reports.

The retarget itself is :mod:`.playback` (each units timeline once per
asset, strikes per character); the USD reading and writing are in
:mod:`usdinteract.usd.retarget_io`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..motion.skeleton import Skeleton


@dataclass
class SourceCharacter:
    """One scene character's played motion on the library skeleton: local rotations (F, J, 4) and
    translations (F, J, 3) with the ground placement in the roots; ``segments`` (start, first, until, patch)
    of ``segment_units``, as the writer recorded them. ``size``: the library body was played scaled by it as a
    whole (a character composed with longer strides), its translations already so."""

    key: str
    name: str
    skeleton: Skeleton
    rotations: np.ndarray
    translations: np.ndarray
    segment_units: list[str] = field(default_factory=list)
    segments: list[tuple[int, int, int, str]] = field(default_factory=list)
    size: float = 1.0


@dataclass
class StrikeContact:
    """One strike's contact distance (m) to the opponent's nearest torso/head joint: the source's, scaled by
    the opponent's size (what the retarget should give), and the retargeted one before and after IK."""

    attacker: str
    frame: int
    effector: str
    source: float
    expected: float
    before: float
    after: float


__all__ = ["SourceCharacter", "StrikeContact"]
