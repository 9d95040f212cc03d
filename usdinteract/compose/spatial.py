"""A uniform-grid spatial hash of where characters will be, and torso-capsule collision tests."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..ground import TORSO_RADIUS, segment_distance
from ..patches.tracks import P

_F64 = np.dtype(np.float64)
TORSO = (P["hips"], P["neck"])   # the track points a torso capsule runs between
COLLISION_MARGIN = 0.02  # m beyond touching capsules
REACH = 2 * TORSO_RADIUS + COLLISION_MARGIN


class GridHash:
    """Characters registered by the ground bounding box of their committed future (cell size ``cell`` m).

    Each character's box is kept as its range of cells (x from ``i0`` to
    ``i1``, z from ``k0`` to ``k1``); a query's box overlaps it when the
    ranges overlap on both axes (the characters sharing a cell with it): one
    comparison over every registered character, in character order.
    """

    _OFF = 1 << 62     # a box row no query reaches (characters not registered)

    def __init__(self, cell: float = 3.0, capacity: int = 0) -> None:
        """``capacity``: characters 0 .. capacity - 1 expected (more grow the arrays)."""
        self.cell = float(cell)
        # rows i0, k0, -i1, -k1 per character (column): it overlaps a query (qi0, qk0, qi1, qk1) when each is
        # <= the query's (qi1, qk1, -qi0, -qk0): one comparison of the four rows, then their "and"
        self._box = np.full((4, max(int(capacity), 0)), self._OFF, np.int64)
        self._query = np.zeros((4, 1), np.int64)

    def _range(self, lo, hi) -> tuple[int, int, int, int]:
        c = self.cell
        if type(lo) is np.ndarray and type(hi) is np.ndarray and lo.dtype is _F64 and hi.dtype is _F64 \
                and lo.shape == hi.shape == (2,):
            # Python float // is np.floor_divide (fmod, then floor): the same cells without numpy scalars
            (x0, z0), (x1, z1) = lo.tolist(), hi.tolist()
            return int(x0 // c), int(x1 // c), int(z0 // c), int(z1 // c)
        return int(lo[0] // c), int(hi[0] // c), int(lo[1] // c), int(hi[1] // c)

    def _grow(self, char: int) -> None:
        size = max(2 * self._box.shape[1], char + 1, 64)
        box = np.full((4, size), self._OFF, np.int64)
        box[:, :self._box.shape[1]] = self._box
        self._box = box

    def update(self, char: int, lo, hi) -> None:
        """(Re)register ``char`` over the box [lo, hi] (x, z)."""
        i0, i1, k0, k1 = self._range(lo, hi)
        if char >= self._box.shape[1]:
            self._grow(char)
        self._box[:, char] = (i0, k0, -i1, -k1) if i0 <= i1 and k0 <= k1 else self._OFF

    def remove(self, char: int) -> None:
        """``char`` is nowhere (no query finds it until it is registered again)."""
        if char < self._box.shape[1]:
            self._box[:, char] = self._OFF

    def query_array(self, lo, hi) -> np.ndarray:
        """Characters whose box may overlap [lo, hi], sorted (int64)."""
        i0, i1, k0, k1 = self._range(lo, hi)
        if i0 > i1 or k0 > k1:
            return np.zeros(0, np.int64)
        q = self._query
        q[0, 0], q[1, 0], q[2, 0], q[3, 0] = i1, k1, -i0, -k0
        hit = np.logical_and.reduce(self._box <= q, axis=0)
        return hit.nonzero()[0]

    def query(self, lo, hi) -> set[int]:
        """Characters whose box may overlap [lo, hi]."""
        return set(self.query_array(lo, hi).tolist())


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


def any_contact(a: np.ndarray, da: np.ndarray, b: np.ndarray, db: np.ndarray,
                ra: np.ndarray | None = None, rb: np.ndarray | None = None) -> bool:
    """Does any torso capsule of ``a`` (T, k, 2, 3) touch one of ``b`` (T, m, 2, 3) on the same frame?

    ``da``/``db`` are their :func:`torso_discs`; only the (frame, pair) entries
    whose discs are within reach get the exact segment distance. NaN never
    touches. ``ra`` (k,) / ``rb`` (m,): each capsule's radius (characters of
    other sizes, :class:`BodyScales`); None: the library's ``TORSO_RADIUS``.
    """
    dx = da[:, :, None, 0] - db[:, None, :, 0]
    dz = da[:, :, None, 1] - db[:, None, :, 1]
    if ra is None and rb is None:
        gap: np.ndarray | float = REACH
    else:
        ra = np.full(a.shape[1], TORSO_RADIUS) if ra is None else np.asarray(ra, float)
        rb = np.full(b.shape[1], TORSO_RADIUS) if rb is None else np.asarray(rb, float)
        gap = (ra[:, None] + rb[None, :] + COLLISION_MARGIN)[None]            # (1, k, m)
    reach = da[:, :, None, 2] + db[:, None, :, 2] + gap
    t, i, j = np.nonzero(dx * dx + dz * dz < reach * reach)
    if t.size == 0:
        return False
    p, q = a[t, i], b[t, j]
    d = segment_distance(p[:, 0], p[:, 1], q[:, 0], q[:, 1])
    limit = gap if np.isscalar(gap) else np.broadcast_to(gap, reach.shape)[t, i, j]
    return bool(np.any(d < limit))


@dataclass(frozen=True)
class BodyScales:
    """Each character's body against the library skeleton's (characters retargeted onto other assets).

    ``size`` (n,) scales the torso capsule's radius and the distance a patch
    puts it from its partners (its standing height over the library
    skeleton's), ``legs`` (n,) the hips' height over the ground (leg length),
    ``torso`` (n,) the hips-to-neck length. Arrays of length 1 apply to every
    character. All 1: the library's own body (and the composer's behaviour
    without assets, to the byte).
    """

    size: np.ndarray
    legs: np.ndarray
    torso: np.ndarray

    @classmethod
    def uniform(cls, size: float = 1.0, legs: float = 1.0, torso: float = 1.0) -> BodyScales:
        """One body for every character."""
        return cls(np.array([float(size)]), np.array([float(legs)]), np.array([float(torso)]))

    @classmethod
    def of(cls, size: Sequence[float], legs: Sequence[float], torso: Sequence[float]) -> BodyScales:
        """Per-character scales (equal lengths)."""
        arrays = [np.asarray(v, float).reshape(-1) for v in (size, legs, torso)]
        if len({a.size for a in arrays}) != 1:
            raise ValueError("body scales: size, legs and torso need one value per character each")
        return cls(*arrays)

    @property
    def is_unit(self) -> bool:
        """Every character has the library skeleton's body."""
        return bool(np.all(self.size == 1.0) and np.all(self.legs == 1.0) and np.all(self.torso == 1.0))

    def for_characters(self, characters: int) -> BodyScales:
        """The scales of ``characters`` characters (length-1 arrays repeated); ValueError on another count."""
        n = self.size.size
        if n == characters:
            return self
        if n == 1:
            return BodyScales(*(np.repeat(a, characters) for a in (self.size, self.legs, self.torso)))
        raise ValueError(f"body scales for {n} characters given to a composer of {characters}")

    def part(self, first: int, count: int) -> BodyScales:
        """The scales of characters ``first`` .. ``first + count - 1`` (a tile's; length-1 scales stay as they are)."""
        if self.size.size == 1:
            return self
        return BodyScales(*(a[first:first + count] for a in (self.size, self.legs, self.torso)))

    @staticmethod
    def _at(values: np.ndarray, chars: np.ndarray | Sequence[int] | int) -> np.ndarray:
        chars = np.asarray(chars)
        return values[np.zeros_like(chars)] if values.size == 1 else values[chars]

    def sizes(self, chars: np.ndarray | Sequence[int] | int) -> np.ndarray:
        """``size`` of ``chars``."""
        return self._at(self.size, chars)

    def strides(self, chars: np.ndarray | Sequence[int] | int) -> np.ndarray:
        """Stride scale of ``chars``: their legs' (a longer leg steps further in the same motion)."""
        return self._at(self.legs, chars)

    def radius(self, chars: np.ndarray | Sequence[int] | int) -> np.ndarray:
        """Torso capsule radii (m) of ``chars``."""
        return TORSO_RADIUS * self._at(self.size, chars)

    def torsos(self, torso: np.ndarray, chars: np.ndarray | Sequence[int] | int, axis: int = 0) -> np.ndarray:
        """Torso points (..., 2, 3) of the library skeleton resized for ``chars`` (along ``axis`` of ``torso``):
        the hips stay over their ground point at their height times ``legs``, the neck ``torso`` times as far
        from them (as the retargeted character's hips follow the composed ground path, see
        :mod:`usdinteract.retarget.transfer`)."""
        shape = [1] * (torso.ndim - 2)
        chars = np.asarray(chars)
        if chars.ndim:
            shape[axis] = chars.size
        legs = self._at(self.legs, chars).reshape(shape)
        k = self._at(self.torso, chars).reshape(shape + [1])
        hips = torso[..., 0, :].astype(np.float64)
        hips[..., 1] *= legs
        neck = hips + k * (torso[..., 1, :] - torso[..., 0, :])
        return np.stack([hips, neck], axis=-2).astype(np.float32)
