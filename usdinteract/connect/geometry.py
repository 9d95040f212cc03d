"""Per-patch arrays the connectivity tests need: torso capsules, roots, pose ids and action keys.

Every patch's frames are stored back to back (ragged, ``offset`` per patch)
so pairwise tests gather exactly the frames they need: no padding to the
longest patch. Points come from the same chaining and placement as
:func:`usdinteract.patches.trajectory.patch_points` (the search's), with the
chained unit paths cached because thousands of patches reuse a few paths.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..ground import TORSO_RADIUS, rotate_xz, wrap_angle
from ..patches.patch import InteractionPatch, PatchActor
from ..patches.schedule import frame_index
from ..patches.search import chain
from ..patches.tracks import P, UnitTrack

TORSO_POINTS = (P["hips"], P["neck"])
COLLISION_MARGIN = 0.02  # m beyond touching capsules: mocap jitter and skinning make 'just touching' read as contact


@dataclass
class PatchGeometry:
    """Columnar view of N patches; frame arrays are ragged over ``offset``.

    W is the most characters of a patch (2 when every patch has two):
    ``torso`` (F, W, 2, 3) hips/neck of every character per frame, ``root``
    (F, W, 3) each character's (x, z, heading), both in the patch frame;
    ``start_pose``/``end_pose`` (N, W) pose ids into ``pose_names`` (-1 past
    a patch's own characters, ``n_chars``); ``circle`` (N, W, 3) a ground
    circle (cx, cz, radius) holding each character's torso over the whole
    patch, ``end_circle`` the same for the last frame (where a leaving
    character stands).
    """

    names: list[str]
    actors: list[tuple[PatchActor, ...]]
    fps: float
    n_frames: np.ndarray
    offset: np.ndarray
    torso: np.ndarray
    root: np.ndarray
    start_config: np.ndarray
    end_config: np.ndarray
    start_pose: np.ndarray
    end_pose: np.ndarray
    pose_names: list[str]
    circle: np.ndarray
    end_circle: np.ndarray
    n_chars: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.n_chars is None:
            self.n_chars = np.array([len(a) for a in self.actors], np.int64)

    @property
    def width(self) -> int:
        """W: characters per patch in the frame arrays."""
        return int(self.start_pose.shape[1]) if self.start_pose.ndim == 2 else 2

    def __len__(self) -> int:
        return len(self.names)

    def unit_start_frames(self, p: int, c: int) -> np.ndarray:
        """Start frame of each unit of patch ``p``'s character ``c`` (1..N)."""
        return np.round(np.asarray(self.actors[p][c - 1].start_times) * self.fps).astype(np.int64)


def _bound_circle(xz: np.ndarray) -> np.ndarray:
    """(cx, cz, radius) of a circle containing all ``xz`` (M, 2) points (box centre: cheap, conservative)."""
    lo, hi = xz.min(axis=0), xz.max(axis=0)
    c = (lo + hi) / 2
    return np.array([c[0], c[1], float(np.max(np.linalg.norm(xz - c, axis=1)))])


def patch_geometry(patches: Sequence[InteractionPatch], tracks: dict[str, UnitTrack],
                   fps: float | None = None) -> PatchGeometry:
    """Build the arrays for ``patches`` from the library's unit tracks."""
    fps = float(fps if fps is not None else (patches[0].fps if patches else 30.0))
    paths: dict[tuple[str, ...], object] = {}
    local: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
    pose_ids: dict[str, int] = {}
    n = len(patches)
    w = max([2, *(len(p.actors) for p in patches)])
    n_frames = np.zeros(n, np.int64)
    torso_parts, root_parts = [], []
    start_pose = np.full((n, w), -1, np.int64)
    end_pose = np.full((n, w), -1, np.int64)
    circle = np.zeros((n, w, 3))
    end_circle = np.zeros((n, w, 3))
    pts_idx = [*TORSO_POINTS, P["root"]]
    for k, patch in enumerate(patches):
        total = int(round(patch.duration * fps)) + 1
        n_frames[k] = total
        tor = np.zeros((total, w, 2, 3))
        roo = np.zeros((total, w, 3))
        for actor in patch.actors:
            c = actor.char - 1
            starts = np.round(np.asarray(actor.start_times) * fps).astype(np.int64)
            key = (tuple(actor.units), tuple(starts.tolist()), total)
            if key not in local:
                names = tuple(actor.units)
                if names not in paths:
                    paths[names] = chain([tracks[u] for u in names])
                path = paths[names]
                idx = frame_index(starts, path.starts, np.array([u.frames for u in path.units]), total)
                local[key] = (path.points[idx][:, pts_idx], path.heading[idx])
            p, h = local[key]
            x0, z0, h0 = patch.placement(actor.char)
            x, z = rotate_xz(p[..., 0], p[..., 2], h0)
            tor[:, c, :, 0] = x[:, :2] + x0
            tor[:, c, :, 1] = p[:, :2, 1]
            tor[:, c, :, 2] = z[:, :2] + z0
            roo[:, c, 0] = x[:, 2] + x0
            roo[:, c, 1] = z[:, 2] + z0
            roo[:, c, 2] = wrap_angle(h + h0)
            start_pose[k, c] = pose_ids.setdefault(actor.start_pose, len(pose_ids))
            end_pose[k, c] = pose_ids.setdefault(actor.end_pose, len(pose_ids))
            circle[k, c] = _bound_circle(tor[:, c, :, ::2].reshape(-1, 2))
            end_circle[k, c] = _bound_circle(tor[-1, c, :, ::2])
        torso_parts.append(tor)
        root_parts.append(roo)
    offset = np.concatenate([[0], np.cumsum(n_frames)]).astype(np.int64)
    return PatchGeometry(
        names=[p.name for p in patches], actors=[tuple(p.actors) for p in patches], fps=fps,
        n_frames=n_frames, offset=offset,
        torso=np.concatenate(torso_parts).astype(np.float32) if n else np.zeros((0, w, 2, 3), np.float32),
        root=np.concatenate(root_parts) if n else np.zeros((0, w, 3)),
        start_config=np.array([p.start_config for p in patches], float).reshape(n, 3),
        end_config=np.array([p.end_config for p in patches], float).reshape(n, 3),
        start_pose=start_pose, end_pose=end_pose, pose_names=list(pose_ids),
        circle=circle, end_circle=end_circle,
    )


def align(a_pose: np.ndarray, b_pose: np.ndarray) -> np.ndarray:
    """(dx, dz, yaw) mapping root poses ``b_pose`` (..., 3: x, z, heading) onto ``a_pose``.

    A point q of B's frame lands at rot(q, yaw) + (dx, dz) in A's frame.
    """
    yaw = wrap_angle(a_pose[..., 2] - b_pose[..., 2])
    bx, bz = rotate_xz(b_pose[..., 0], b_pose[..., 1], yaw)
    return np.stack([a_pose[..., 0] - bx, a_pose[..., 1] - bz, yaw], axis=-1)


def transform_xz(x: np.ndarray, z: np.ndarray, placement: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ground coordinates of B's frame in A's frame under ``placement`` (..., 3), broadcast."""
    rx, rz = rotate_xz(x, z, placement[..., 2])
    return rx + placement[..., 0], rz + placement[..., 1]


def collision_threshold(margin: float = COLLISION_MARGIN) -> float:
    """Capsule axis distance below which two torsos collide."""
    return 2 * TORSO_RADIUS + margin


def configs_from_roots(g: PatchGeometry) -> tuple[np.ndarray, np.ndarray]:
    """(start, end) relative configurations (N, 3) recomputed from the placed roots."""
    def conf(f: np.ndarray) -> np.ndarray:
        r1, r2 = g.root[f, 0], g.root[f, 1]
        dx, dz = r2[:, 0] - r1[:, 0], r2[:, 1] - r1[:, 1]
        b = np.arctan2(dx, dz)
        return np.stack([np.hypot(dx, dz), wrap_angle(b - r1[:, 2]), wrap_angle(b + np.pi - r2[:, 2])], axis=1)

    return conf(g.offset[:-1]), conf(g.offset[1:] - 1)
