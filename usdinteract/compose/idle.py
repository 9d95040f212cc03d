"""Characters standing in place: loops of the library's idle unit where their pose has one, else a held pose.

A character that waits, or never finds anything to do, is still a valid
character: it plays its pose's idle unit over and over (each loop placed
where the previous one ended) when the library has an idle unit that starts
and ends in that pose without moving off (a *loopable* idle), and otherwise
holds the first frame of a unit that starts in its pose.
"""

from __future__ import annotations

import numpy as np

from ..ground import wrap_angle
from .locomotion import Locomotion
from .prepared import UnitPlacement

IDLE_LABEL = "idle"
LOOP_DRIFT = 0.01                   # m an idle unit may end off its start and still loop
LOOP_TURN = float(np.radians(1.0))  # rad it may end turned


class Idle:
    """A library's ways of standing still, per standard pose."""

    def __init__(self, locomotion: Locomotion) -> None:
        self.locomotion = locomotion
        self.loop: dict[str, str] = {}
        self.first: dict[str, str] = {}
        for tr in sorted(locomotion.tracks.values(), key=lambda u: u.name):
            self.first.setdefault(tr.start_pose, tr.name)
            loopable = (tr.label == IDLE_LABEL and tr.start_pose == tr.end_pose and tr.frames > 2
                        and float(np.hypot(tr.end[0], tr.end[1])) <= LOOP_DRIFT
                        and abs(float(wrap_angle(tr.end[2]))) <= LOOP_TURN)
            if loopable:
                self.loop.setdefault(tr.start_pose, tr.name)
                self.first[tr.start_pose] = self.loop[tr.start_pose]

    def loop_frames(self, pose: str) -> int:
        """Frames one idle loop of ``pose`` adds (0: the pose has no loopable idle)."""
        name = self.loop.get(pose)
        return self.locomotion.tracks[name].frames - 1 if name else 0

    def loops(self, pose: str, start3: np.ndarray, frames: int, stride: float = 1.0
              ) -> tuple[np.ndarray, np.ndarray, list[UnitPlacement]]:
        """Root (n, 3), torso (n, 2, 3) and placed units of idle loops from ground pose ``start3`` over ``frames``.

        Whole loops, the last one cut at ``frames`` (only where nothing follows it, as at the end of the scene);
        ``stride`` as for :meth:`.Locomotion.chain_points`.
        """
        name = self.loop[pose]
        k = max(1, -(-(frames - 1) // self.loop_frames(pose)))
        root, torso, placed = self.locomotion.chain_points([name] * k, start3, stride=stride)
        n = min(frames, root.shape[0])
        kept = [(u, off, where, min(count, n - off)) for u, off, where, count in placed if off < n]
        return root[:n], torso[:n], kept

    def hold_unit(self, pose: str) -> str | None:
        """A unit whose first frame shows ``pose`` (its idle first), for a character that just stands."""
        return self.first.get(pose)
