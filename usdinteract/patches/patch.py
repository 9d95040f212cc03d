"""InteractionPatch and PatchActor: plain data for a found two-character interaction."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class PatchActor:
    """One character of a patch: its ordered units with start times (s, patch time)."""

    char: int
    units: list[str]
    start_times: list[float]
    start_pose: str
    end_pose: str


@dataclass
class InteractionPatch:
    """A two-character interaction: pattern, actors, initial condition, configurations, score.

    The patch frame puts character 1's root at the origin facing +Z at t = 0;
    character 2 stands at distance ``r`` along bearing ``theta1`` from
    character 1's heading, turned so that the joining line makes ``theta2``
    with its own heading. ``delay`` is character 2's launch delay relative to
    character 1 (s; negative when character 1 starts later).
    """

    name: str
    pattern: str
    entries: list[tuple[int, str]]
    actors: tuple[PatchActor, PatchActor]
    r: float
    theta1: float
    theta2: float
    delay: float
    start_config: np.ndarray
    end_config: np.ndarray
    duration: float
    score: float
    terms: dict[str, float] = field(default_factory=dict)
    fps: float = 30.0

    def actor(self, char: int) -> PatchActor:
        return self.actors[char - 1]

    def placement(self, char: int) -> tuple[float, float, float]:
        """(x, z, heading) of the character's start root in the patch frame."""
        if char == 1:
            return (0.0, 0.0, 0.0)
        x, z = self.r * np.sin(self.theta1), self.r * np.cos(self.theta1)
        h = np.pi - np.mod(np.pi - (self.theta1 + np.pi - self.theta2), 2 * np.pi)
        return (float(x), float(z), float(h))
