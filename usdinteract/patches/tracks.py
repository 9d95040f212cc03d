"""Per-unit body-part trajectories in the unit's start frame, precomputed once per library.

The search evaluates thousands of candidate placements; it only ever needs a
few body points per frame, so they are extracted here from FK once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..actions.library import MotionLibrary
from ..actions.unit import ActionUnit
from ..ground import rotate_xz, wrap_angle
from .strikes import joint_role, strike_region, struck_bones

# "strike" is each unit's own effector joint (the hips when it has none), exactly the joint the stage measures.
TRACK_POINTS = ("root", "hips", "neck", "head", "chest", "l_hand", "r_hand", "l_foot", "r_foot", "l_knee", "r_knee",
                "spine", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_hip", "r_hip", "strike")
P = {name: i for i, name in enumerate(TRACK_POINTS)}
# Bones the search may measure a blow against, as track points; per unit only those that are real
# parent-child bones of its skeleton count (UnitTrack.head_bones/body_bones), so the search's bones are a
# subset of the skeleton's and its distance to the struck region is never below the stage's.
BONES = (("neck", "head"), ("hips", "spine"), ("spine", "chest"), ("chest", "neck"),
         ("l_shoulder", "l_elbow"), ("l_elbow", "l_hand"), ("r_shoulder", "r_elbow"), ("r_elbow", "r_hand"),
         ("hips", "l_hip"), ("l_hip", "l_knee"), ("l_knee", "l_foot"),
         ("hips", "r_hip"), ("r_hip", "r_knee"), ("r_knee", "r_foot"))
BONE_POINTS = np.array([[P[a], P[b]] for a, b in BONES], dtype=np.int64)

@dataclass
class UnitTrack:
    """Body points (F, P, 3) and heading (F,) of one unit, root at the origin facing +Z at frame 0.

    ``key`` is the impact frame relative to the unit start (-1: none),
    ``receive`` the frame a reaction takes the blow or evades it most,
    ``effector`` the track point that strikes (-1: none), ``end`` the
    (x, z, heading) of the last frame's root, to chain the next unit.
    ``region`` is where a reaction takes a blow ('head' or 'body',
    patches.strikes.strike_region), ``head_bones``/``body_bones`` which of
    ``BONES`` are real bones of that region in this unit's skeleton.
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
    region: str = ""
    head_bones: np.ndarray = field(default_factory=lambda: np.zeros(len(BONES), dtype=bool))
    body_bones: np.ndarray = field(default_factory=lambda: np.zeros(len(BONES), dtype=bool))

    @property
    def frames(self) -> int:
        return self.points.shape[0]


def unit_track(library: MotionLibrary, unit: ActionUnit) -> UnitTrack:
    """Extract a unit's track from its clip's FK."""
    clip = library.clips[unit.clip]
    skel = clip.skeleton
    pos = clip.positions[unit.start: unit.end + 1]
    roles = skel.roles
    eff_name = unit.effector or (unit.launch.effector if unit.launch else None)
    try:
        eff_joint = skel.index(eff_name) if eff_name else -1
    except KeyError:
        eff_joint = -1
    cols, joints = [], []
    for name in TRACK_POINTS:
        if name == "strike":
            j = eff_joint if eff_joint >= 0 else roles["hips"]
        elif name == "root":
            j = roles["hips"]
        elif name == "neck":
            j = roles.get("neck", roles.get("head", roles["hips"]))
        elif name == "chest":
            j = roles.get("chest", roles.get("spine", roles["hips"]))
        else:
            j = roles.get(name, roles.get(name.replace("hand", "elbow").replace("foot", "knee"), roles["hips"]))
        cols.append(pos[:, j])
        joints.append(j)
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
    effector = P["strike"] if eff_joint >= 0 else -1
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
    pairs = [(joints[a], joints[b]) for a, b in BONE_POINTS]
    masks = {}
    for reg in ("head", "body"):
        real = {tuple(int(x) for x in bone) for bone in struck_bones(skel, reg)}
        masks[reg] = np.array([pair in real for pair in pairs], dtype=bool)
    region = strike_region(unit.label, joint_role(skel, unit.effector)) if unit.kind == "reaction" else ""
    return UnitTrack(unit.name, unit.label, unit.kind, unit.start_pose, unit.end_pose,
                     pts, heading, key, receive, effector, end, region, masks["head"], masks["body"])


def library_tracks(library: MotionLibrary) -> dict[str, UnitTrack]:
    """Tracks of every unit, keyed by unit name."""
    return {u.name: unit_track(library, u) for u in library.units}
