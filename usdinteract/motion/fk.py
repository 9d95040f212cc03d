"""Vectorized forward kinematics: one pass over joints, all frames at once."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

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
    world_rot: list[Rotation | None] = [None] * nj
    gq = np.empty((nf, nj, 4))
    gp = np.empty((nf, nj, 3))
    for j in range(nj):
        local = Rotation.from_quat(rotations[:, j])
        p = skeleton.parents[j]
        if p < 0:
            world_rot[j] = local
            gp[:, j] = translations[:, j]
        else:
            parent = world_rot[p]
            world_rot[j] = parent * local
            gp[:, j] = gp[:, p] + parent.apply(translations[:, j])
        gq[:, j] = world_rot[j].as_quat()
    return gq, gp


def end_site_positions(
    skeleton: Skeleton, world_rotations: np.ndarray, world_positions: np.ndarray
) -> dict[int, np.ndarray]:
    """World positions (F, 3) of each End Site, keyed by its parent joint."""
    out: dict[int, np.ndarray] = {}
    for j, off in skeleton.end_sites.items():
        out[j] = world_positions[:, j] + Rotation.from_quat(world_rotations[:, j]).apply(off)
    return out
