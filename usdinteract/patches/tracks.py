"""Per-unit body-part trajectories in the unit's start frame, precomputed once per library.

The search evaluates thousands of candidate placements; it only ever needs a
few body points per frame, so they are extracted here from FK once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..actions.library import MotionLibrary
from ..actions.unit import ActionUnit
from ..ground import rotate_xz, wrap_angle

TRACK_POINTS = ("root", "hips", "neck", "head", "chest", "l_hand", "r_hand", "l_foot", "r_foot", "l_knee", "r_knee")
P = {name: i for i, name in enumerate(TRACK_POINTS)}

# Which track point stands for a joint of a given role (effectors and targets).
_ROLE_TO_POINT = {
    "hips": "hips", "spine": "chest", "chest": "chest", "neck": "neck", "head": "head",
    "l_shoulder": "l_hand", "l_elbow": "l_hand", "l_hand": "l_hand",
    "r_shoulder": "r_hand", "r_elbow": "r_hand", "r_hand": "r_hand",
    "l_hip": "l_knee", "l_knee": "l_knee", "l_foot": "l_foot", "l_toe": "l_foot",
    "r_hip": "r_knee", "r_knee": "r_knee", "r_foot": "r_foot", "r_toe": "r_foot",
}


@dataclass
class UnitTrack:
    """Body points (F, P, 3) and heading (F,) of one unit, root at the origin facing +Z at frame 0.

    ``key`` is the impact frame relative to the unit start (-1: none),
    ``receive`` the frame a reaction takes the blow or evades it most,
    ``effector`` the track point that strikes (-1: none), ``end`` the
    (x, z, heading) of the last frame's root, to chain the next unit.
    """

    name: str
    label: str
    kind: str
    start_pose: str
    end_pose: str
    points: np.ndarray
    heading: np.ndarray
    key: int
    receive: int
    effector: int
    end: np.ndarray

    @property
    def frames(self) -> int:
        return self.points.shape[0]


def _joint_point(skel_roles: dict[str, int], joint: int) -> str | None:
    for role, j in skel_roles.items():
        if j == joint and role in _ROLE_TO_POINT:
            return _ROLE_TO_POINT[role]
    return None


def unit_track(library: MotionLibrary, unit: ActionUnit) -> UnitTrack:
    """Extract a unit's track from its clip's FK."""
    clip = library.clips[unit.clip]
    skel = clip.skeleton
    pos = clip.positions[unit.start: unit.end + 1]
    roles = skel.roles
    cols = []
    for name in TRACK_POINTS:
        if name == "root":
            j = roles["hips"]
        elif name == "neck":
            j = roles.get("neck", roles.get("head", roles["hips"]))
        elif name == "chest":
            j = roles.get("chest", roles.get("spine", roles["hips"]))
        else:
            j = roles.get(name, roles.get(name.replace("hand", "elbow").replace("foot", "knee"), roles["hips"]))
        cols.append(pos[:, j])
    pts = np.stack(cols, axis=1).copy()
    pts[:, P["root"], 1] = 0.0
    head = clip.headings()[unit.start: unit.end + 1]
    origin = pts[0, P["root"]].copy()
    h0 = head[0]
    rel = pts - origin
    x, z = rotate_xz(rel[..., 0], rel[..., 2], -h0)
    pts = np.stack([x, rel[..., 1], z], axis=-1)
    heading = wrap_angle(head - h0)

    key = -1 if unit.key_frame is None or unit.key_frame < 0 else int(unit.key_frame - unit.start)
    effector = -1
    eff_name = unit.effector or (unit.launch.effector if unit.launch else None)
    if eff_name:
        try:
            point = _joint_point(roles, skel.index(eff_name))
        except KeyError:
            point = None
        effector = P[point] if point else -1
    if unit.kind == "reaction":
        if key >= 0:
            receive = key
        else:
            disp = np.linalg.norm(pts[:, P["head"]] - pts[0, P["head"]], axis=-1)
            receive = int(np.argmax(disp))
    else:
        receive = -1
    if unit.kind == "attack" and key < 0 and effector >= 0:
        ext = np.linalg.norm(pts[:, effector] - pts[:, P["chest"]], axis=-1)
        key = int(np.argmax(ext))
    end = np.array([pts[-1, P["root"], 0], pts[-1, P["root"], 2], heading[-1]])
    return UnitTrack(unit.name, unit.label, unit.kind, unit.start_pose, unit.end_pose,
                     pts, heading, key, receive, effector, end)


def library_tracks(library: MotionLibrary) -> dict[str, UnitTrack]:
    """Tracks of every unit, keyed by unit name."""
    return {u.name: unit_track(library, u) for u in library.units}
