"""Scene: what the composer produces and the scene writer writes — characters as timelines of placed units."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Segment:
    """One action unit played by one character.

    The unit's first used frame plays at scene frame ``start``; the unit is
    placed rigidly on the ground so that its start root (ground projection of
    the hips at unit frame ``first``) is at (``x``, ``z``) facing ``yaw``
    (radians, 0 = +Z) — the same placement as ``patches.bake.place_clip``.
    ``count`` unit frames are used (None: to the unit's end). ``patch`` names
    the patch the segment belongs to (None for locomotion and waiting).
    """

    unit: str
    start: int
    x: float
    z: float
    yaw: float
    first: int = 0
    count: int | None = None
    patch: str | None = None


@dataclass
class SceneCharacter:
    """A character's timeline: segments in time order; between them it holds its last pose.

    ``stride``: its body plays every unit scaled by this about the unit's
    start on the ground (a character of longer legs, composed for a retarget
    asset): the segments' placements are where its own strides take it, and
    writers show the library body scaled by ``stride`` (1: the library's).
    """

    name: str
    segments: list[Segment] = field(default_factory=list)
    enter: int = 0      # first scene frame it is in the scene
    exit: int | None = None  # last frame (None: to the end)
    eliminated: int | None = None  # knocked out for good: the frame it stays down from (None: never)
    stride: float = 1.0


@dataclass
class SceneEvent:
    """One use of a patch: which patch, which scene characters (in the patch's order), when."""

    patch: str
    characters: tuple[str, str]
    start: int
    end: int
    join: str = "new"   # "new", "temporal" or "spatial"


@dataclass
class Scene:
    """A composed scene at ``fps`` over frames 0..frames-1 on an arena of ``arena`` (width, depth) metres."""

    fps: float
    frames: int
    characters: list[SceneCharacter]
    events: list[SceneEvent]
    arena: tuple[float, float] = (20.0, 20.0)
    seed: int = 0
    library: str = ""
    meta: dict = field(default_factory=dict)

    def interaction_share(self) -> float:
        """Character-frames inside an event (its start to its end) over character-frames present (entry to exit)."""
        busy = {c.name: np.zeros(self.frames, bool) for c in self.characters}
        for e in self.events:
            for n in e.characters:
                busy[n][e.start:e.end + 1] = True
        def until(c: SceneCharacter) -> int:
            return self.frames if c.exit is None else c.exit + 1

        present = sum(until(c) - c.enter for c in self.characters)
        inside = sum(int(busy[c.name][c.enter:until(c)].sum()) for c in self.characters)
        return inside / max(present, 1)

    def opponents(self) -> dict[str, list[str]]:
        """Per character, the others it shares an event with (sorted; empty for one that never fought)."""
        met: dict[str, set[str]] = {c.name: set() for c in self.characters}
        for e in self.events:
            for a in e.characters:
                met.setdefault(a, set()).update(b for b in e.characters if b != a)
        return {name: sorted(v) for name, v in met.items()}

    def comings_and_goings(self) -> dict[str, dict[str, dict]]:
        """Who walked in after the start, walked off, was knocked out for good: frames per character.

        ``arrivals`` {name: entry frame}, ``departures`` {name: last frame}
        (walked off the arena), ``eliminations`` {name: {"down": frame it
        stays down from, "removed": its last frame or None}}.
        """
        out: dict[str, dict[str, dict]] = {"arrivals": {}, "departures": {}, "eliminations": {}}
        for c in self.characters:
            if c.enter > 0:
                out["arrivals"][c.name] = c.enter
            if c.eliminated is not None:
                out["eliminations"][c.name] = {"down": c.eliminated, "removed": c.exit}
            elif c.exit is not None:
                out["departures"][c.name] = c.exit
        return out
