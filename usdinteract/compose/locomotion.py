"""The seed's locomotion planner: nearest standard configuration (Eq. 2, 3) and unit-by-unit travel."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..actions.unit import LOCOMOTION_LABELS
from ..motion.clip import wrap_angle
from ..patches.search import _rot_xz
from ..patches.tracks import UnitTrack

POSITION_TOLERANCE = 0.15          # m
HEADING_TOLERANCE = np.radians(15.0)


def configuration_distance(current: np.ndarray, standard: np.ndarray) -> np.ndarray:
    """Eq. 2: F = (r_c - r_s)^2 + (theta1_c - theta1_s)^2 + (theta2_c - theta2_s)^2 (angles wrapped)."""
    c = np.asarray(current, float)
    s = np.asarray(standard, float)
    d = c - s
    d[..., 1:] = wrap_angle(d[..., 1:])
    return np.sum(d * d, axis=-1)


def nearest_configuration(current: np.ndarray, standards: np.ndarray) -> int:
    """Eq. 3: argmin_j F(P_c, P_j) over the (N, 3) standard configurations."""
    return int(np.argmin(configuration_distance(current, standards)))


def relative_configuration(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(r, theta1, theta2) of two ground poses (x, z, heading), as the patches define it."""
    dx, dz = b[0] - a[0], b[1] - a[1]
    line = np.arctan2(dx, dz)
    return np.array([np.hypot(dx, dz), float(wrap_angle(line - a[2])), float(wrap_angle(line + np.pi - b[2]))])


@dataclass
class Moves:
    """The locomotion units a character can chain from a standard pose: end displacement and length."""

    names: list[str]
    dx: np.ndarray
    dz: np.ndarray
    dh: np.ndarray
    frames: np.ndarray   # frames each unit adds to the timeline (junction frame shared)
    yaw: np.ndarray      # extra yaw the unit is placed with (a small snap at its junction)

    def __len__(self) -> int:
        return len(self.names)


TRIM_YAW = np.radians(10.0)   # per-junction heading trim: turns come in fixed steps, targets do not


def locomotion_moves(tracks: dict[str, UnitTrack], trim: float = TRIM_YAW) -> dict[str, Moves]:
    """Per standard pose, the locomotion units that start and end in it (one per label: the first by name).

    Each unit also comes placed with +-``trim`` extra yaw, so a chain can reach
    headings between the library's fixed turn steps by small snaps at junctions.
    """
    by_pose: dict[str, dict[str, UnitTrack]] = {}
    for t in sorted(tracks.values(), key=lambda t: t.name):
        if t.label in LOCOMOTION_LABELS and t.start_pose == t.end_pose and t.frames > 1:
            by_pose.setdefault(t.start_pose, {}).setdefault(t.label, t)
    out = {}
    for pose, units in by_pose.items():
        us = [u for u in units.values() for _ in range(3)]
        yaw = np.tile([0.0, trim, -trim], len(units))
        ex, ez = _rot_xz(np.array([u.end[0] for u in us]), np.array([u.end[1] for u in us]), yaw)
        out[pose] = Moves([u.name for u in us], ex, ez, np.array([u.end[2] for u in us]) + yaw,
                          np.array([u.frames - 1 for u in us], np.int64), yaw)
    return out


def plan_path(start: np.ndarray, target: np.ndarray, moves: Moves, *, tol_pos: float = POSITION_TOLERANCE,
              tol_heading: float = HEADING_TOLERANCE, beam: int = 24, max_units: int = 24) -> list[int] | None:
    """Unit indices of ``moves`` taking ground pose ``start`` (x, z, h) to within tolerance of ``target``.

    A beam search over unit sequences (vectorized over beam x units): far from
    the target only distance counts, close to it heading too, and fewer frames
    win among states that arrive. None when no sequence arrives in ``max_units``.
    """
    sx, sz, sh = (float(v) for v in start)
    tx, tz, th = (float(v) for v in target)
    if np.hypot(tx - sx, tz - sz) <= tol_pos and abs(float(wrap_angle(th - sh))) <= tol_heading:
        return []
    if len(moves) == 0:
        return None
    x, z, h = np.array([sx]), np.array([sz]), np.array([sh])
    frames = np.zeros(1)
    seqs: list[list[int]] = [[]]
    u = len(moves)
    for _ in range(max_units):
        ex, ez = _rot_xz(moves.dx[None, :], moves.dz[None, :], h[:, None])
        nx, nz = (x[:, None] + ex).ravel(), (z[:, None] + ez).ravel()
        nh = wrap_angle(h[:, None] + moves.dh[None, :]).ravel()
        nf = (frames[:, None] + moves.frames[None, :]).ravel()
        dist = np.hypot(tx - nx, tz - nz)
        herr = np.abs(wrap_angle(th - nh))
        done = np.nonzero((dist <= tol_pos) & (herr <= tol_heading))[0]
        if done.size:
            best = done[np.argmin(nf[done])]
            return seqs[best // u] + [int(best % u)]
        cost = dist + np.where(dist < 0.6, 0.25 * herr, 0.0) + 1e-4 * nf
        keep = np.argsort(cost, kind="stable")[:beam]
        x, z, h, frames = nx[keep], nz[keep], nh[keep], nf[keep]
        seqs = [seqs[k // u] + [int(k % u)] for k in keep]
    return None


def travel_estimate(start: np.ndarray, target: np.ndarray, speed: float = 0.6, turn_rate: float = 1.0) -> float:
    """Rough seconds to walk from ``start`` to ``target`` (for ranking before planning)."""
    d = float(np.hypot(target[0] - start[0], target[1] - start[1]))
    turn = abs(float(wrap_angle(np.arctan2(target[0] - start[0], target[1] - start[1]) - start[2]))) if d > 0.3 else 0.0
    return d / speed + (turn + abs(float(wrap_angle(target[2] - start[2])))) / turn_rate
