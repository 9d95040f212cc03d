"""InteractionPatch and PatchActor: plain data for a found interaction of two to four characters."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

InitialCondition = tuple[float, float, float, float]   # (r, theta1, theta2, delay s) relative to character 1


@dataclass
class PatchActor:
    """One character of a patch: its ordered units with start times (s, patch time).

    ``initial`` is the (r, theta1, theta2, delay) of a third or fourth
    character relative to character 1 (see :class:`InteractionPatch`); None
    for characters 1 and 2, whose relation is the patch's own fields.
    """

    char: int
    units: list[str]
    start_times: list[float]
    start_pose: str
    end_pose: str
    initial: InitialCondition | None = None


@dataclass
class InteractionPatch:
    """An interaction of 2-4 characters: pattern, actors, initial condition, configurations, score.

    The patch frame puts character 1's root at the origin facing +Z at t = 0;
    character 2 stands at distance ``r`` along bearing ``theta1`` from
    character 1's heading, turned so that the joining line makes ``theta2``
    with its own heading. ``delay`` is character 2's launch delay relative to
    character 1 (s; negative when character 1 starts later). Every further
    character k is placed the same way relative to character 1, by its
    actor's ``initial``. ``start_config``/``end_config`` relate characters 1
    and 2.
    """

    name: str
    pattern: str
    entries: list[tuple[int, str]]
    actors: tuple[PatchActor, ...]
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

    @property
    def characters(self) -> int:
        """How many characters the patch has."""
        return len(self.actors)

    def actor(self, char: int) -> PatchActor:
        return self.actors[char - 1]

    def initial(self, char: int) -> InitialCondition:
        """(r, theta1, theta2, delay) of ``char`` relative to character 1 (zeros for character 1)."""
        if char == 1:
            return (0.0, 0.0, 0.0, 0.0)
        if char == 2:
            return (self.r, self.theta1, self.theta2, self.delay)
        init = self.actor(char).initial
        if init is None:
            raise ValueError(f"patch {self.name!r}: actor {char} has no initial condition")
        return init

    def placement(self, char: int) -> tuple[float, float, float]:
        """(x, z, heading) of the character's start root in the patch frame."""
        if char == 1:
            return (0.0, 0.0, 0.0)
        r, theta1, theta2, _ = self.initial(char)
        x, z, h = placement_of(r, theta1, theta2)
        return (float(x), float(z), float(h))


def placement_of(r, theta1, theta2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, z, heading) of a character at (r, theta1, theta2) from character 1 at the origin facing +Z; broadcasts."""
    x, z = r * np.sin(theta1), r * np.cos(theta1)
    h = np.pi - np.mod(np.pi - (theta1 + np.pi - theta2), 2 * np.pi)
    return x, z, h
