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


def _column(v, k: int) -> np.ndarray:
    """``v`` (one value or ``k``) as ``k`` int64 values (np.full: broadcast_to costs microseconds a call)."""
    return np.full(k, v, np.int64) if isinstance(v, int | np.integer) else np.broadcast_to(np.asarray(v, np.int64), (k,))


class CandidateBlock:
    """Candidates of one kind as parallel arrays (a :class:`Candidate` is made only for those tried)."""

    FIELDS = ("join", "patch", "start", "role1", "role2", "mover", "mover2", "delay", "walk", "shared", "placement",
              "role3", "role4", "mover3", "mover4")

    def __init__(self, join: int, patch, start, placement, role1, role2, mover, delay, source: Instance | None = None,
                 shared=-1, walk=None, mover2=-1, role3=-1, role4=-1, mover3=-1, mover4=-1) -> None:
        k = len(patch)
        self.join = np.full(k, join, np.int64)
        self.patch = np.asarray(patch, np.int64)
        self.start = np.asarray(start, np.int64)
        self.placement = np.asarray(placement, float).reshape(k, 3)
        self.role1 = np.asarray(role1, np.int64)
        self.role2 = np.asarray(role2, np.int64)
        self.mover = np.asarray(mover, np.int64)        # the character walked over (-1: nobody)
        self.mover2 = _column(mover2, k)   # a second one (both walk to meet)
        self.delay = np.asarray(delay, float)          # s from the earliest launch until it can launch, plus the walk
        self.walk = np.zeros(k) if walk is None else np.asarray(walk, float)   # the mover's part of the delay
        self.shared = _column(shared, k)
        # a patch of three or four characters: its roles 3 and 4, and those walked over beside the first two
        self.role3 = _column(role3, k)
        self.role4 = _column(role4, k)
        self.mover3 = _column(mover3, k)
        self.mover4 = _column(mover4, k)
        self.source = [source] * k

    def __len__(self) -> int:
        return len(self.patch)

    @classmethod
    def _of(cls, fields: dict, source: list) -> CandidateBlock:
        block = cls.__new__(cls)
        block.__dict__.update(fields)
        block.source = source
        return block

    @classmethod
    def concatenate(cls, blocks: Sequence[CandidateBlock]) -> CandidateBlock:
        """All of ``blocks`` as one."""
        return cls._of({f: np.concatenate([getattr(k, f) for k in blocks]) for f in cls.FIELDS},
                       [s for k in blocks for s in k.source])

    def take(self, index: np.ndarray) -> CandidateBlock:
        """The candidates at ``index``."""
        return self._of({f: getattr(self, f)[index] for f in self.FIELDS}, [self.source[i] for i in index])

    def candidate(self, i: int, score: float = 0.0) -> Candidate:
        """Candidate ``i`` on its own."""
        roles = {1: int(self.role1[i]), 2: int(self.role2[i])}
        roles.update({r: int(v[i]) for r, v in ((3, self.role3), (4, self.role4)) if v[i] >= 0})
        role_of = {ch: r for r, ch in roles.items()}
        movers = {int(m[i]): role_of[int(m[i])] for m in (self.mover, self.mover2, self.mover3, self.mover4)
                  if m[i] >= 0}
        return Candidate(int(self.patch[i]), int(self.start[i]), self.placement[i], roles, movers,
                         JOINS[int(self.join[i])], int(self.shared[i]), self.source[i], float(score))
