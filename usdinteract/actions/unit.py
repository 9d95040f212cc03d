"""Action units, standard poses and launch parameters: plain data."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Labels whose unit needs a partner: attacks carry launch parameters.
ATTACK_LABELS = frozenset({"jab", "straight", "punch", "low_kick", "high_kick", "kick", "slash"})
REACTION_LABELS = frozenset({"avoid", "dodge", "hit_head", "hit_body", "knockdown", "fall", "block"})
LOCOMOTION_LABELS = frozenset({"walk", "step_back", "sidestep", "turn_left", "turn_right", "run", "retreat"})


def label_kind(label: str) -> str:
    """'attack', 'reaction', 'locomotion' or 'other' for a unit label."""
    if label in ATTACK_LABELS:
        return "attack"
    if label in REACTION_LABELS:
        return "reaction"
    if label in LOCOMOTION_LABELS:
        return "locomotion"
    return "other"


@dataclass
class LaunchParams:
    """Where and when an action is effective, from body-segment trajectories.

    All in the actor's heading frame at the unit's first frame (origin at the
    root's ground projection, +Z forward, +X left): ``reach`` is the
    effector's ground distance from the start root at the key frame,
    ``direction`` the effector's bearing (radians, 0 = straight ahead),
    ``height`` its height above ground, ``effector_offset`` the full 3-vector.
    """

    effector: str
    key_frame: int
    reach: float
    direction: float
    height: float
    effector_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class StandardPose:
    """A cluster of near-identical boundary poses: a state of the action graph.

    ``feature`` is the cluster centre (joint positions in the heading-aligned
    root frame, flattened); ``members`` lists (clip, frame) boundary frames.
    """

    name: str
    feature: np.ndarray
    members: list[tuple[str, int]] = field(default_factory=list)


@dataclass
class ActionUnit:
    """A labelled frame range [start, end] (inclusive) of a clip: an edge of the graph.

    ``key_frame`` is absolute in the clip; ``start_pose``/``end_pose`` name
    standard poses once the library is clustered.
    """

    name: str
    label: str
    clip: str
    start: int
    end: int
    key_frame: int | None = None
    effector: str | None = None
    start_pose: str = ""
    end_pose: str = ""
    launch: LaunchParams | None = None

    @property
    def num_frames(self) -> int:
        return self.end - self.start + 1

    @property
    def kind(self) -> str:
        return label_kind(self.label)
