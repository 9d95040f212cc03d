"""Vectorized forward kinematics: one pass over joints, all frames at once."""

from __future__ import annotations

import numpy as np

from .quat import qmul, qrotate
from .skeleton import Skeleton


def forward_kinematics(
    skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World joint rotations (F, J, 4; x, y, z, w) and positions (F, J, 3).

    ``rotations`` are local (F, J, 4) quaternions, ``translations`` local
    (F, J, 3) translations from the parent. The loop runs over joints (tens),
    never over frames.
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    translations = np.asarray(translations, dtype=np.float64)
    nf, nj = rotations.shape[:2]
    local = rotations / np.linalg.norm(rotations, axis=-1, keepdims=True)
    gq = np.empty((nf, nj, 4))
    gp = np.empty((nf, nj, 3))
    for j in range(nj):
        p = skeleton.parents[j]
        if p < 0:
            gq[:, j] = local[:, j]
            gp[:, j] = translations[:, j]
        else:
            gq[:, j] = qmul(gq[:, p], local[:, j])
            gp[:, j] = gp[:, p] + qrotate(gq[:, p], translations[:, j])
    return gq, gp


def end_site_positions(
    skeleton: Skeleton, world_rotations: np.ndarray, world_positions: np.ndarray
) -> dict[int, np.ndarray]:
    """World positions (F, 3) of each End Site, keyed by its parent joint."""
    out: dict[int, np.ndarray] = {}
    for j, off in skeleton.end_sites.items():
        out[j] = world_positions[:, j] + qrotate(world_rotations[:, j], np.broadcast_to(off, world_positions[:, j].shape))
    return out
