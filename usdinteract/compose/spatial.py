"""A uniform-grid spatial hash of where characters will be, and torso-capsule collision tests."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from ..ground import TORSO_RADIUS, segment_distance
from ..patches.tracks import P

TORSO = (P["hips"], P["neck"])   # the track points a torso capsule runs between
COLLISION_MARGIN = 0.02  # m beyond touching capsules
REACH = 2 * TORSO_RADIUS + COLLISION_MARGIN


class GridHash:
    """Characters registered by the ground bounding box of their committed future (cell size ``cell`` m)."""

    def __init__(self, cell: float = 3.0) -> None:
        self.cell = float(cell)
        self.cells: dict[tuple[int, int], set[int]] = defaultdict(set)
        self.where: dict[int, list[tuple[int, int]]] = {}

    def _keys(self, lo, hi) -> list[tuple[int, int]]:
        c = self.cell
        i0, k0 = int(lo[0] // c), int(lo[1] // c)
        i1, k1 = int(hi[0] // c), int(hi[1] // c)
        return [(i, k) for i in range(i0, i1 + 1) for k in range(k0, k1 + 1)]

    def update(self, char: int, lo, hi) -> None:
        """(Re)register ``char`` over the box [lo, hi] (x, z)."""
        keys = self._keys(lo, hi)
        old = self.where.get(char)
        if old == keys:
            return
        self.remove(char)
        cells = self.cells
        for key in keys:
            cells[key].add(char)
        self.where[char] = keys

    def remove(self, char: int) -> None:
        for key in self.where.pop(char, ()):
            self.cells[key].discard(char)

    def query(self, lo, hi) -> set[int]:
        """Characters whose box may overlap [lo, hi]."""
        out: set[int] = set()
        cells = self.cells
        for key in self._keys(lo, hi):
            s = cells.get(key)
            if s:
                out |= s
        return out


def torso_discs(torso: np.ndarray) -> np.ndarray:
    """Ground disc (centre x, centre z, radius) bounding each torso segment's projection: (..., 2, 3) -> (..., 3).

    A segment's ground projection lies within the disc around its midpoint
    with half its projected length, and 3-D distance is never below projected
    distance, so two capsules whose discs are ``REACH`` apart cannot touch.
    """
    a, b = torso[..., 0, :], torso[..., 1, :]
    out = np.empty(torso.shape[:-2] + (3,), np.float32)
    out[..., 0] = 0.5 * (a[..., 0] + b[..., 0])
    out[..., 1] = 0.5 * (a[..., 2] + b[..., 2])
    out[..., 2] = 0.5 * np.hypot(a[..., 0] - b[..., 0], a[..., 2] - b[..., 2])
    return out


def capsules_collide(a: np.ndarray, b: np.ndarray, margin: float = COLLISION_MARGIN) -> np.ndarray:
    """Per frame, do torso capsules ``a`` (T, k, 2, 3) and ``b`` (T, m, 2, 3) (hips, neck) penetrate? -> (T, k, m).

    NaN (absent) never collides.
    """
    d = segment_distance(a[:, :, None, 0], a[:, :, None, 1], b[:, None, :, 0], b[:, None, :, 1])
    return d < 2 * TORSO_RADIUS + margin


def any_contact(a: np.ndarray, da: np.ndarray, b: np.ndarray, db: np.ndarray) -> bool:
    """Does any torso capsule of ``a`` (T, k, 2, 3) touch one of ``b`` (T, m, 2, 3) on the same frame?

    ``da``/``db`` are their :func:`torso_discs`; only the (frame, pair) entries
    whose discs are within reach get the exact segment distance. NaN never
    touches.
    """
    dx = da[:, :, None, 0] - db[:, None, :, 0]
    dz = da[:, :, None, 1] - db[:, None, :, 1]
    reach = da[:, :, None, 2] + db[:, None, :, 2] + REACH
    t, i, j = np.nonzero(dx * dx + dz * dz < reach * reach)
    if t.size == 0:
        return False
    p, q = a[t, i], b[t, j]
    d = segment_distance(p[:, 0], p[:, 1], q[:, 0], q[:, 1])
    return bool(np.any(d < REACH))
