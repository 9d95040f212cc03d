"""Analytic two-bone IK (hip-knee-ankle, shoulder-elbow-wrist), vectorized over frames."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _basis(direction: np.ndarray, hinge: np.ndarray) -> np.ndarray:
    """Orthonormal frames (..., 3, 3) with columns [direction, hinge x direction, hinge]."""
    return np.stack([direction, np.cross(hinge, direction), hinge], axis=-1)


def two_bone_ik(
    start: np.ndarray,
    target: np.ndarray,
    pole: np.ndarray,
    upper_len: float,
    lower_len: float,
    rest_dir: np.ndarray | tuple[float, float, float] = (0.0, -1.0, 0.0),
    rest_pole: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 1.0),
    max_stretch: float = 0.9995,
) -> tuple[Rotation, Rotation, np.ndarray, np.ndarray]:
    """World rotations of a two-bone chain reaching ``target`` from ``start``.

    ``start``/``target``/``pole`` are (F, 3) world points/directions: the middle
    joint bends toward ``pole`` (the knee's or elbow's pointing direction). Both
    bones lie along ``rest_dir`` at zero rotation with the middle joint pointing
    along ``rest_pole`` (a straight limb, as in a standing rest pose). Targets
    beyond ``max_stretch`` of the chain length are pulled in along the line, so
    the returned end position (F, 3) can differ from ``target``; callers check
    it. Returns (upper world rotation, lower world rotation, middle joint
    position, end position).
    """
    start = np.atleast_2d(np.asarray(start, dtype=np.float64))
    target = np.atleast_2d(np.asarray(target, dtype=np.float64))
    pole = np.atleast_2d(np.asarray(pole, dtype=np.float64))
    a, b = float(upper_len), float(lower_len)
    span = target - start
    dist = np.linalg.norm(span, axis=-1)
    u = _unit(span)
    d = np.clip(dist, abs(a - b) + 1e-6, (a + b) * max_stretch)
    along = (a * a - b * b + d * d) / (2.0 * d)
    height = np.sqrt(np.maximum(a * a - along * along, 0.0))
    # pole component perpendicular to the limb line; fall back to any perpendicular
    p = pole - np.sum(pole * u, axis=-1, keepdims=True) * u
    bad = np.linalg.norm(p, axis=-1) < 1e-6
    if np.any(bad):
        alt = np.cross(u[bad], [1.0, 0.0, 0.0])
        alt[np.linalg.norm(alt, axis=-1) < 1e-6] = [0.0, 0.0, 1.0]
        p[bad] = alt
    p = _unit(p)
    mid = start + u * along[:, None] + p * height[:, None]
    end = start + u * d[:, None]
    d1 = _unit(mid - start)
    d2 = _unit(end - mid)
    hinge = _unit(np.cross(d1, p))
    rd = _unit(np.asarray(rest_dir, dtype=np.float64))
    rp = np.asarray(rest_pole, dtype=np.float64)
    rp = _unit(rp - np.dot(rp, rd) * rd)
    rest = _basis(rd, _unit(np.cross(rd, rp)))
    upper = Rotation.from_matrix(_basis(d1, hinge) @ rest.T)
    lower = Rotation.from_matrix(_basis(d2, hinge) @ rest.T)
    return upper, lower, mid, end
