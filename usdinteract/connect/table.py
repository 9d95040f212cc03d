"""ConnectivityTable: which patches follow (temporal) or join (spatial) which, as columnar arrays."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TEMPORAL = 0
SPATIAL = 1
NEWCOMER = 0  # in character_map: B's character is not one of A's
NO_CHARACTER = -1  # in character_map: B has fewer characters than the map's width


@dataclass
class ConnectivityTable:
    """Entries A -> B over the ordered ``patches`` (names); one row per entry.

    ``kind`` TEMPORAL/SPATIAL; ``case`` which disjunct of the seed's
    TEMPORAL CONCATENATION (0-5, in the order the seed lists them) or SPATIAL
    COMBINATION (0-4) holds (6 and 5 for entries with a patch of three or
    four characters, connect.build); ``character_map[i] = (a_of_b1, a_of_b2,
    ...)`` gives for each of B's characters the character of A it is (1..4),
    or NEWCOMER, and NO_CHARACTER past B's characters (the width is the most
    characters of a patch: 2 when every patch has two); ``time_offset`` the start of B relative to the start of A (s);
    ``placement`` (dx, dz, yaw) places B's patch frame in A's patch frame.
    """

    patches: list[str]
    kind: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint8))
    source: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    target: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    case: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint8))
    character_map: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int32))
    time_offset: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    placement: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    r_tolerance: float = 0.15
    angle_tolerance: float = float(np.radians(15.0))

    def __len__(self) -> int:
        return int(self.source.shape[0])

    def successors(self, patch: int, kind: int | None = None) -> np.ndarray:
        """Entry indices whose source is ``patch`` (optionally of one kind)."""
        m = self.source == patch
        if kind is not None:
            m &= self.kind == kind
        return np.nonzero(m)[0]
