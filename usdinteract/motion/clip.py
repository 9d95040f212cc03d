"""MotionClip: local joint rotations and translations sampled at a fixed rate."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation

from .fk import forward_kinematics
from .skeleton import Skeleton

UP = np.array([0.0, 1.0, 0.0])


@dataclass(eq=False)
class MotionClip:
    """One take of one character, in metres, Y up, at ``fps`` frames per second.

    ``rotations`` (F, J, 4) are local unit quaternions (x, y, z, w, scipy's
    order); ``translations`` (F, J, 3) local translations from the parent (the
    skeleton offsets where the source has no position channels).
    """

    name: str
    skeleton: Skeleton
    rotations: np.ndarray
    translations: np.ndarray
    fps: float = 30.0
    source: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.rotations = np.ascontiguousarray(self.rotations, dtype=np.float64)
        self.translations = np.ascontiguousarray(self.translations, dtype=np.float64)
        nj = self.skeleton.num_joints
        if self.rotations.ndim != 3 or self.rotations.shape[1:] != (nj, 4):
            raise ValueError(f"rotations must be (F, {nj}, 4), got {self.rotations.shape}")
        if self.translations.shape != self.rotations.shape[:2] + (3,):
            raise ValueError(f"translations must be (F, {nj}, 3), got {self.translations.shape}")

    @property
    def num_frames(self) -> int:
        return self.rotations.shape[0]

    @property
    def duration(self) -> float:
        return (self.num_frames - 1) / self.fps

    @cached_property
    def world(self) -> tuple[np.ndarray, np.ndarray]:
        """(world rotations (F, J, 4), world positions (F, J, 3)), cached."""
        return forward_kinematics(self.skeleton, self.rotations, self.translations)

    @property
    def positions(self) -> np.ndarray:
        return self.world[1]

    def slice(self, start: int, stop: int, name: str | None = None) -> MotionClip:
        """Frames ``start`` (inclusive) to ``stop`` (exclusive) as a new clip."""
        return MotionClip(
            name=name or f"{self.name}[{start}:{stop}]",
            skeleton=self.skeleton,
            rotations=self.rotations[start:stop],
            translations=self.translations[start:stop],
            fps=self.fps,
            source=self.source,
        )

    # --- ground-plane root trajectory -------------------------------------
    def root_positions(self) -> np.ndarray:
        """Ground projection (F, 3) of the hips, y = 0."""
        p = self.positions[:, self.skeleton.roles["hips"]].copy()
        p[:, 1] = 0.0
        return p

    def headings(self) -> np.ndarray:
        """Facing angle (F,) on the ground, radians, 0 = +Z, positive toward +X (see facing_angles)."""
        return facing_angles(self.skeleton, *self.world)


def heading_angles(skeleton: Skeleton, positions: np.ndarray) -> np.ndarray:
    """Torso heading from the left-right axis of hips and shoulders.

    Facing +Z with Y up puts the character's left at +X (right-handed), so
    forward = left x up.
    """
    r = skeleton.roles
    across = np.zeros(positions.shape[:-2] + (3,))
    if "l_hip" in r and "r_hip" in r:
        across += positions[..., r["l_hip"], :] - positions[..., r["r_hip"], :]
    if "l_shoulder" in r and "r_shoulder" in r:
        across += positions[..., r["l_shoulder"], :] - positions[..., r["r_shoulder"], :]
    fwd = np.cross(across, UP)
    return np.arctan2(fwd[..., 0], fwd[..., 2])


def head_forward_axis(skeleton: Skeleton) -> np.ndarray | None:
    """The head joint's forward axis in its own frame, from the rest pose (None without a head).

    The rest pose's torso heading says where the rest pose faces; the head's
    rest rotation maps that direction into the head's frame.
    """
    cached = getattr(skeleton, "_head_forward", "unset")
    if not isinstance(cached, str):
        return cached
    axis = None
    h = skeleton.roles.get("head")
    if h is not None:
        rq, rp = forward_kinematics(skeleton, skeleton.rest_rotations[None], skeleton.rest_translations[None])
        face = float(heading_angles(skeleton, rp)[0])
        fwd = np.array([np.sin(face), 0.0, np.cos(face)])
        axis = Rotation.from_quat(rq[0, h]).inv().apply(fwd)
    skeleton._head_forward = axis
    return axis


def facing_angles(skeleton: Skeleton, world_rotations: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Where the character faces: the head's look direction on the ground, blended with the torso heading.

    A boxer's bladed guard turns hips and shoulders 20-45 degrees away from
    the opponent while the head looks at him; the head is what a viewer reads
    as facing. Where the head looks up or down (lying, ducking) its ground
    projection is unreliable, so the torso heading takes over smoothly.
    """
    torso = heading_angles(skeleton, positions)
    axis = head_forward_axis(skeleton)
    if axis is None:
        return torso
    lead = world_rotations.shape[:-2]
    f = Rotation.from_quat(world_rotations[..., skeleton.roles["head"], :].reshape(-1, 4)).apply(axis)
    f = f.reshape(lead + (3,))
    w = np.clip((0.8 - np.abs(f[..., 1])) / 0.4, 0.0, 1.0)
    g = np.hypot(f[..., 0], f[..., 2])
    g = np.where(g > 1e-9, g, 1.0)
    x = w * f[..., 0] / g + (1 - w) * np.sin(torso)
    z = w * f[..., 2] / g + (1 - w) * np.cos(torso)
    return np.arctan2(x, z)


def yaw_rotation(angles: np.ndarray | float) -> Rotation:
    """Rotation about +Y by ``angles`` (heading convention: 0 faces +Z)."""
    return Rotation.from_rotvec(np.multiply.outer(np.atleast_1d(angles), UP))


