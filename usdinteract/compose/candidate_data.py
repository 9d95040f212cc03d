"""Candidates as data: a committed patch use (:class:`Instance`), one candidate to plan (:class:`Candidate`)
and candidates of one kind as parallel arrays (:class:`CandidateBlock`), which
:mod:`usdinteract.compose.candidates` generates and ranks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

NEW_PAIR, TEMPORAL_JOIN, SPATIAL_JOIN = 0, 1, 2
JOINS = ("new", "temporal", "spatial")      # by the codes above


@dataclass
class Instance:
    """One committed use of a patch: its characters (in role order), launch and end frames, placement."""

    patch: int
    characters: tuple[int, ...]
    start: int
    end: int
    placement: np.ndarray
    extended: bool = False           # a spatial join already continues one of its characters
    carried: int = -1                # the character a spatial join carried into it (-1: none) ...
    carried_until: int = -1          # ... playing the unit(s) it shares with its old patch until this frame


@dataclass
class Candidate:
    """A patch a pair could play: launch no earlier than ``start``, placed at ``placement``."""

    patch: int
    start: int                        # earliest launch frame
    placement: np.ndarray
    roles: dict[int, int]             # patch role (1..N) -> character
    movers: dict[int, int]            # character -> role it must walk to
    join: str                         # "new", "temporal" or "spatial"
    shared: int = -1                  # spatial: the character carried through
    source: Instance | None = None    # spatial: the patch use joined
    score: float = 0.0


_INTS = ("join", "patch", "start", "role1", "role2", "mover", "mover2", "shared", "role3", "role4", "mover3", "mover4")
_FLOATS = ("delay", "walk")


def _row(table: str, i: int, doc: str) -> property:
    """Row ``i`` of a block's ``table`` (its int64 or float64 fields, one row each) as a read-only attribute."""
    return property(lambda self: getattr(self, table)[i], doc=doc)


class CandidateBlock:
    """Candidates of one kind as parallel arrays (a :class:`Candidate` is made only for those tried).

    The int fields are the rows of one (12, K) int64 array and ``delay``
    and ``walk`` those of one (2, K) float64 array, so joining blocks and
    taking some of their candidates is a call per table, not per field.
    """

    FIELDS = _INTS + _FLOATS + ("placement",)

    join = _row("_ints", 0, "NEW_PAIR, TEMPORAL_JOIN or SPATIAL_JOIN")
    patch = _row("_ints", 1, "the patch")
    start = _row("_ints", 2, "the earliest launch frame")
    role1 = _row("_ints", 3, "the character in role 1")
    role2 = _row("_ints", 4, "the character in role 2")
    mover = _row("_ints", 5, "the character walked over (-1: nobody)")
    mover2 = _row("_ints", 6, "a second one (both walk to meet)")
    shared = _row("_ints", 7, "spatial: the character carried through")
    # a patch of three or four characters: its roles 3 and 4, and those walked over beside the first two
    role3 = _row("_ints", 8, "the character in role 3 (-1: none)")
    role4 = _row("_ints", 9, "the character in role 4 (-1: none)")
    mover3 = _row("_ints", 10, "a third one walked over")
    mover4 = _row("_ints", 11, "a fourth one walked over")
    delay = _row("_floats", 0, "s from the earliest launch until it can launch, plus the walk")
    walk = _row("_floats", 1, "the mover's part of the delay")

    def __init__(self, join: int, patch, start, placement, role1, role2, mover, delay, source: Instance | None = None,
                 shared=-1, walk=None, mover2=-1, role3=-1, role4=-1, mover3=-1, mover4=-1) -> None:
        k = len(patch)
        ints = self._ints = np.full((len(_INTS), k), -1, np.int64)
        for i, v in enumerate((join, patch, start, role1, role2, mover, mover2, shared, role3, role4, mover3, mover4)):
            if not (type(v) is int and v == -1):      # the rows left -1 (no such role or mover) are most
                ints[i] = v
        floats = self._floats = np.empty((2, k))
        floats[0] = delay
        floats[1] = 0.0 if walk is None else walk
        self.placement = np.asarray(placement, float).reshape(k, 3)
        self.source = [source] * k

    def roles(self) -> np.ndarray:
        """Every candidate's characters in roles 1 to 4 (4, K) (-1: no such role)."""
        return self._ints[[3, 4, 8, 9]]

    def __len__(self) -> int:
        return self._ints.shape[1]

    @classmethod
    def _tables(cls, ints: np.ndarray, floats: np.ndarray, placement: np.ndarray, source: list) -> CandidateBlock:
        block = cls.__new__(cls)
        block._ints, block._floats, block.placement, block.source = ints, floats, placement, source
        return block

    @classmethod
    def concatenate(cls, blocks: Sequence[CandidateBlock]) -> CandidateBlock:
        """All of ``blocks`` as one."""
        return cls._tables(np.concatenate([k._ints for k in blocks], axis=1),
                           np.concatenate([k._floats for k in blocks], axis=1),
                           np.concatenate([k.placement for k in blocks]), [s for k in blocks for s in k.source])

    def take(self, index: np.ndarray) -> CandidateBlock:
        """The candidates at ``index``."""
        source = self.source
        return self._tables(self._ints[:, index], self._floats[:, index], self.placement[index],
                            [source[i] for i in np.asarray(index).tolist()])

    def candidate(self, i: int, score: float = 0.0) -> Candidate:
        """Candidate ``i`` on its own."""
        join, patch, start, role1, role2, mover, mover2, shared, role3, role4, mover3, mover4 = \
            self._ints[:, i].tolist()
        roles = {1: role1, 2: role2}
        roles.update({r: v for r, v in ((3, role3), (4, role4)) if v >= 0})
        role_of = {ch: r for r, ch in roles.items()}
        movers = {m: role_of[m] for m in (mover, mover2, mover3, mover4) if m >= 0}
        return Candidate(patch, start, self.placement[i], roles, movers, JOINS[join], shared, self.source[i],
                         float(score))
