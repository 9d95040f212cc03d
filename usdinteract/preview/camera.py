"""Preview cameras: a perspective shot framing the action, an orthographic top view, an orbit.

The camera looks down its -Z axis with +Y up on screen (the USD / OpenGL
convention); pixel (0, 0) is the top-left corner, pixel centres sit at +0.5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CAMERA_MODES = ("auto", "top", "orbit")
_VFOV = np.radians(38.0)
_ELEVATION = np.radians(22.0)
_AZIMUTH_OFFSET = np.radians(18.0)  # a three-quarter view reads better than a flat side view
_ORBIT_PERIOD = 16.0  # seconds per turn: slow enough that the motion still reads
_MARGIN = 0.88


@dataclass(frozen=True)
class Camera:
    """A pinhole (or orthographic) camera over a ``width`` x ``height`` image.

    ``rotation`` rows are the camera's right, up and back axes in world space;
    ``scale`` is the focal length in pixels (perspective) or pixels per metre
    (orthographic).
    """

    width: int
    height: int
    eye: np.ndarray
    rotation: np.ndarray
    scale: float
    ortho: bool = False
    near: float = 0.05
    far: float = 1000.0

    @property
    def world_to_camera(self) -> np.ndarray:
        """4x4 matrix, column-vector convention: p_cam = M @ (x, y, z, 1)."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = -self.rotation @ self.eye
        return m

    @property
    def projection(self) -> np.ndarray:
        """4x4 OpenGL-style projection to clip space; NDC x, y in [-1, 1] span the image."""
        w, h, n, f = self.width, self.height, self.near, self.far
        p = np.zeros((4, 4))
        p[0, 0] = 2.0 * self.scale / w
        p[1, 1] = 2.0 * self.scale / h
        if self.ortho:
            p[2, 2] = -2.0 / (f - n)
            p[2, 3] = -(f + n) / (f - n)
            p[3, 3] = 1.0
        else:
            p[2, 2] = -(f + n) / (f - n)
            p[2, 3] = -2.0 * f * n / (f - n)
            p[3, 2] = -1.0
        return p

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> camera space."""
        return (np.asarray(points, dtype=np.float64) - self.eye) @ self.rotation.T

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., 3) world points -> (..., 2) pixel coordinates and (...,) distance in front."""
        return self.project_camera(self.to_camera(points))

    def project_camera(self, pc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., 3) camera-space points -> (..., 2) pixel coordinates and (...,) distance in front."""
        depth = -pc[..., 2]
        if self.ortho:
            k = self.scale
            u = self.width / 2 + k * pc[..., 0]
            v = self.height / 2 - k * pc[..., 1]
        else:
            d = np.maximum(depth, 1e-9)
            u = self.width / 2 + self.scale * pc[..., 0] / d
            v = self.height / 2 - self.scale * pc[..., 1] / d
        return np.stack([u, v], axis=-1), depth


def _basis(back: np.ndarray, up_hint: np.ndarray) -> np.ndarray:
    back = back / np.linalg.norm(back)
    right = np.cross(up_hint, back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    return np.stack([right, up, back])


def _bbox_corners(points: np.ndarray, pad: float) -> np.ndarray:
    lo = points.min(axis=0) - pad
    hi = points.max(axis=0) + pad
    lo[1] = min(lo[1], 0.0)  # keep the ground under the feet in shot
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _base_azimuth(points: np.ndarray) -> float:
    """Look along the minor axis of the ground spread so the action spreads across the frame."""
    xz = points[:, [0, 2]] - points[:, [0, 2]].mean(axis=0)
    cov = xz.T @ xz / max(len(xz), 1)
    evals, evecs = np.linalg.eigh(cov)
    if evals[1] <= 1e-9 or evals[0] / evals[1] > 0.6:
        minor = np.array([0.0, 1.0])  # no clear spread: the canonical front (+Z)
    else:
        minor = evecs[:, 0]
        # deterministic side: camera on the +Z half (sees canonical fronts), then +X
        if minor[1] < -1e-9 or (abs(minor[1]) <= 1e-9 and minor[0] < 0):
            minor = -minor
    return float(np.arctan2(minor[0], minor[1])) + _AZIMUTH_OFFSET


def _fit_distance(corners_rel: np.ndarray, rot: np.ndarray, width: int, height: int) -> float:
    ky = np.tan(_VFOV / 2) * _MARGIN
    kx = ky * width / height
    pc = corners_rel @ rot.T  # camera-space offsets from the target
    d = max(np.max(np.abs(pc[:, 0]) / kx + pc[:, 2]), np.max(np.abs(pc[:, 1]) / ky + pc[:, 2]))
    return float(max(d, 1.0))


def _perspective(target: np.ndarray, fit: np.ndarray, az: float, width: int, height: int,
                 dist: float | None = None) -> Camera:
    back = np.array([np.sin(az) * np.cos(_ELEVATION), np.sin(_ELEVATION), np.cos(az) * np.cos(_ELEVATION)])
    rot = _basis(back, np.array([0.0, 1.0, 0.0]))
    if dist is None:
        dist = _fit_distance(fit - target, rot, width, height)
    diag = float(np.linalg.norm(fit.max(axis=0) - fit.min(axis=0)))
    focal = height / 2 / np.tan(_VFOV / 2)
    return Camera(width, height, target + dist * rot[2], rot, float(focal), False,
                  near=0.05, far=dist + 4 * diag + 10.0)


def shot_cameras(points: np.ndarray, n_frames: int, size: tuple[int, int], mode: str = "auto",
                 fps: float = 30.0) -> list[Camera]:
    """One camera per frame framing ``points`` ((N, 3) joints over the whole range).

    ``auto`` and ``top`` are fixed for the whole shot so the motion reads;
    ``orbit`` circles the action at a distance that fits every azimuth.
    """
    if mode not in CAMERA_MODES:
        raise ValueError(f"camera must be one of {', '.join(CAMERA_MODES)}, not {mode!r}")
    width, height = size
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        pts = np.array([[0.0, 0.0, 0.0], [0.0, 1.8, 0.0]])
    if len(pts) > 20000:  # framing needs the hull, not every sample
        pts = pts[:: len(pts) // 20000 + 1]
    corners = _bbox_corners(pts, pad=0.25)
    target = (corners.min(axis=0) + corners.max(axis=0)) / 2
    # fit the joints (padded by a limb radius) and their ground shadows, not the box corners:
    # a box around a spread crowd leaves empty corners that push the camera back
    ground = pts * np.array([1.0, 0.0, 1.0])
    fit = np.concatenate([pts + d for d in 0.15 * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1]])]
                         + [ground])
    if mode == "top":
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        rot = _basis(np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, -1.0]))
        scale = _MARGIN * min(width / max(hi[0] - lo[0], 1e-3), height / max(hi[2] - lo[2], 1e-3))
        eye = np.array([target[0], hi[1] + 5.0, target[2]])
        cam = Camera(width, height, eye, rot, float(scale), True, near=0.0, far=hi[1] - lo[1] + 10.0)
        return [cam] * n_frames
    az0 = _base_azimuth(pts)
    if mode == "auto":
        return [_perspective(target, fit, az0, width, height)] * n_frames
    # orbit: one distance that fits the box from every side, so the shot does not breathe
    rots = [_perspective(target, fit, az0 + a, width, height) for a in np.linspace(0, 2 * np.pi, 24, endpoint=False)]
    dist = max(float(np.linalg.norm(c.eye - target)) for c in rots)
    t = np.arange(n_frames) / float(fps)
    return [_perspective(target, fit, az0 + 2 * np.pi * ti / _ORBIT_PERIOD, width, height, dist) for ti in t]
