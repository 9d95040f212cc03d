"""A uniform-grid spatial hash of where characters will be, and torso-capsule collision tests."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from ..patches.search import TORSO_RADIUS, segment_distance

COLLISION_MARGIN = 0.02  # m beyond touching capsules


class GridHash:
    """Characters registered by the ground bounding box of their committed future (cell size ``cell`` m)."""

    def __init__(self, cell: float = 3.0) -> None:
        self.cell = float(cell)
        self.cells: dict[tuple[int, int], set[int]] = defaultdict(set)
        self.where: dict[int, list[tuple[int, int]]] = {}

    def _keys(self, lo: np.ndarray, hi: np.ndarray) -> list[tuple[int, int]]:
        i0, k0 = np.floor(np.asarray(lo) / self.cell).astype(int)
        i1, k1 = np.floor(np.asarray(hi) / self.cell).astype(int)
        return [(i, k) for i in range(i0, i1 + 1) for k in range(k0, k1 + 1)]

    def update(self, char: int, lo: np.ndarray, hi: np.ndarray) -> None:
        """(Re)register ``char`` over the box [lo, hi] (x, z)."""
        self.remove(char)
        keys = self._keys(lo, hi)
        for key in keys:
            self.cells[key].add(char)
        self.where[char] = keys

    def remove(self, char: int) -> None:
        for key in self.where.pop(char, ()):
            self.cells[key].discard(char)

    def query(self, lo: np.ndarray, hi: np.ndarray) -> set[int]:
        """Characters whose box may overlap [lo, hi]."""
        out: set[int] = set()
        for key in self._keys(lo, hi):
            s = self.cells.get(key)
            if s:
                out |= s
        return out


def capsules_collide(a: np.ndarray, b: np.ndarray, margin: float = COLLISION_MARGIN) -> np.ndarray:
    """Per frame, do torso capsules ``a`` (T, k, 2, 3) and ``b`` (T, m, 2, 3) (hips, neck) penetrate? -> (T, k, m).

    NaN (absent) never collides.
    """
    d = segment_distance(a[:, :, None, 0], a[:, :, None, 1], b[:, None, :, 0], b[:, None, :, 1])
    return d < 2 * TORSO_RADIUS + margin
