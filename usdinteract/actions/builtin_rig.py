"""Keyframe rig behind the built-in library: skeleton, pose channels, interpolation, IK solve.

A :class:`Pose` is a handful of animator-style controls in the character's
local frame (metres, radians, Y up, facing +Z, left = +X): pelvis position and
yaw/pitch/roll, torso and head bends, ankle targets with foot yaw/pitch, knee
poles, and fist targets in the chest frame (so the guard follows the torso).
Keys are interpolated with a monotone cubic (no overshoot: a held foot stays
exactly put and never dips under its keyed height; zero velocity at the ends so
units chain smoothly), then legs and arms are solved with analytic two-bone IK
over all frames at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicHermiteSpline
from scipy.spatial.transform import Rotation

from ..ground import rotate_xz
from ..motion.ik import two_bone_ik
from ..motion.skeleton import Skeleton

# name, parent, offset (m): a 1.75 m adult standing with arms down, facing +Z
_JOINTS: list[tuple[str, str | None, tuple[float, float, float]]] = [
    ("Hips", None, (0.0, 0.98, 0.0)),
    ("Spine", "Hips", (0.0, 0.10, 0.0)),
    ("Chest", "Spine", (0.0, 0.20, 0.0)),
    ("Neck", "Chest", (0.0, 0.22, 0.0)),
    ("Head", "Neck", (0.0, 0.10, 0.0)),
    ("Shoulder_L", "Chest", (0.03, 0.16, 0.0)),
    ("UpperArm_L", "Shoulder_L", (0.15, 0.01, 0.0)),
    ("LowerArm_L", "UpperArm_L", (0.0, -0.30, 0.0)),
    ("Hand_L", "LowerArm_L", (0.0, -0.28, 0.0)),
    ("Shoulder_R", "Chest", (-0.03, 0.16, 0.0)),
    ("UpperArm_R", "Shoulder_R", (-0.15, 0.01, 0.0)),
    ("LowerArm_R", "UpperArm_R", (0.0, -0.30, 0.0)),
    ("Hand_R", "LowerArm_R", (0.0, -0.28, 0.0)),
    ("UpperLeg_L", "Hips", (0.09, -0.06, 0.0)),
    ("LowerLeg_L", "UpperLeg_L", (0.0, -0.43, 0.0)),
    ("Foot_L", "LowerLeg_L", (0.0, -0.41, 0.0)),
    ("Toes_L", "Foot_L", (0.0, -0.06, 0.13)),
    ("UpperLeg_R", "Hips", (-0.09, -0.06, 0.0)),
    ("LowerLeg_R", "UpperLeg_R", (0.0, -0.43, 0.0)),
    ("Foot_R", "LowerLeg_R", (0.0, -0.41, 0.0)),
    ("Toes_R", "Foot_R", (0.0, -0.06, 0.13)),
]
_END_SITES = {"Head": (0.0, 0.15, 0.02), "Hand_L": (0.0, -0.09, 0.0), "Hand_R": (0.0, -0.09, 0.0),
              "Toes_L": (0.0, 0.0, 0.06), "Toes_R": (0.0, 0.0, 0.06)}
NAMES = [j[0] for j in _JOINTS]
IDX = {n: i for i, n in enumerate(NAMES)}
_OFF = np.array([j[2] for j in _JOINTS])
# How torso and head bends are shared between their two joints.
_SPINE_SHARE = 0.4
_NECK_SHARE = 0.5


def builtin_skeleton() -> Skeleton:
    """The built-in humanoid: 21 joints, parents first, zero rotation = standing rest pose."""
    parents = np.array([-1 if p is None else IDX[p] for _, p, _ in _JOINTS])
    ends = {IDX[n]: np.array(o) for n, o in _END_SITES.items()}
    return Skeleton(joint_names=list(NAMES), parents=parents, offsets=_OFF.copy(), end_sites=ends, name="Fighter")


# --- pose channels ------------------------------------------------------------
# pelvis: x y z yaw pitch roll (pitch > 0 leans forward, roll > 0 leans right)
# torso/head: yaw pitch roll relative to the parent; foot: ankle x y z, yaw, pitch
# (pitch < 0 lifts the toes); toe: bend; knee/elbow: pole directions; hand: fist
# (wrist) target in the chest frame.
CHANNELS: dict[str, int] = {
    "pelvis": 6, "torso": 3, "head": 3,
    "foot_L": 5, "foot_R": 5, "toe_L": 1, "toe_R": 1, "knee_L": 3, "knee_R": 3,
    "hand_L": 3, "hand_R": 3, "elbow_L": 3, "elbow_R": 3,
}
_SLICES: dict[str, slice] = {}
_o = 0
for _k, _n in CHANNELS.items():
    _SLICES[_k] = slice(_o, _o + _n)
    _o += _n
NUM_CHANNELS = _o
DEG = np.pi / 180.0


def _yaw_apply(v: np.ndarray, a: float) -> np.ndarray:
    x, z = rotate_xz(v[0], v[2], a)
    return np.array([x, v[1], z])


@dataclass
class Pose:
    """A full set of rig controls; helpers return modified copies."""

    values: np.ndarray = field(default_factory=lambda: np.zeros(NUM_CHANNELS))

    def __getitem__(self, key: str) -> np.ndarray:
        return self.values[_SLICES[key]].copy()

    def copy(self) -> Pose:
        return Pose(self.values.copy())

    def set(self, **channels: object) -> Pose:
        """Copy with whole channels replaced (angles in degrees for pelvis/torso/head/foot yaw+pitch/toe)."""
        out = self.copy()
        for k, v in channels.items():
            out.values[_SLICES[k]] = _to_internal(k, np.asarray(v, dtype=np.float64))
        return out

    def add(self, **channels: object) -> Pose:
        """Copy with deltas added (same units as :meth:`set`)."""
        out = self.copy()
        for k, v in channels.items():
            out.values[_SLICES[k]] += _to_internal(k, np.asarray(v, dtype=np.float64))
        return out

    def moved(self, dx: float, dz: float, dyaw_deg: float) -> Pose:
        """The pose carried by a ground move: turn by ``dyaw`` about the origin, then shift."""
        a = dyaw_deg * DEG
        out = self.copy()
        v = out.values
        shift = np.array([dx, 0.0, dz])
        p = _SLICES["pelvis"]
        v[p.start:p.start + 3] = _yaw_apply(v[p.start:p.start + 3], a) + shift
        v[p.start + 3] += a
        for side in "LR":
            f = _SLICES[f"foot_{side}"]
            v[f.start:f.start + 3] = _yaw_apply(v[f.start:f.start + 3], a) + shift
            v[f.start + 3] += a
            k = _SLICES[f"knee_{side}"]
            v[k] = _yaw_apply(v[k], a)
        return out

    def aim(self, side: str, target: tuple[float, float, float] | np.ndarray) -> Pose:
        """Copy with the ``side`` fist placed at ``target`` in the character frame (uses this pose's torso)."""
        rot, pos = torso_frames(self.values[None])
        local = rot["Chest"].inv().apply(np.asarray(target, dtype=np.float64) - pos["Chest"][0])
        out = self.copy()
        out.values[_SLICES[f"hand_{side}"]] = local[0]
        return out

    def fist(self, side: str) -> np.ndarray:
        """The ``side`` fist target in the character frame."""
        rot, pos = torso_frames(self.values[None])
        return (pos["Chest"] + rot["Chest"].apply(self[f"hand_{side}"][None]))[0]

    def plant(self, side: str, x: float, z: float, yaw_deg: float) -> Pose:
        """Copy with the ``side`` foot flat on the ground at (x, z), knee pointing along the foot."""
        out = self.set(**{f"foot_{side}": [x, ANKLE_HEIGHT, z, yaw_deg, 0.0], f"toe_{side}": 0.0})
        return out.set(**{f"knee_{side}": knee_pole(side, yaw_deg)})


ANKLE_HEIGHT = 0.08  # ankle above the ground with the foot flat (toes then at 2 cm)


def knee_pole(side: str, yaw_deg: float) -> np.ndarray:
    """Knees point along the foot, a little outward."""
    out = 8.0 if side == "L" else -8.0
    a = (yaw_deg + out) * DEG
    return np.array([np.sin(a), 0.0, np.cos(a)])


def _to_internal(key: str, v: np.ndarray) -> np.ndarray:
    v = v.copy().reshape(-1)
    if key == "pelvis":
        v[3:] *= DEG
    elif key in ("torso", "head") or key.startswith("toe_"):
        v *= DEG
    elif key.startswith("foot_"):
        v[3:] *= DEG
    return v


# --- interpolation ------------------------------------------------------------
def _monotone_slopes(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Fritsch-Carlson slopes (K, C), zero at the ends and at local extrema."""
    h = np.diff(t)[:, None]
    delta = np.diff(y, axis=0) / h
    d = np.zeros_like(y)
    if len(t) > 2:
        d0, d1 = delta[:-1], delta[1:]
        h0, h1 = h[:-1], h[1:]
        w1, w2 = 2 * h1 + h0, h1 + 2 * h0
        same = (d0 * d1) > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            hm = (w1 + w2) / (w1 / d0 + w2 / d1)
        d[1:-1] = np.where(same, hm, 0.0)
    return d


def sample_keys(keys: list[tuple[float, Pose]], fps: float) -> tuple[np.ndarray, list[float]]:
    """Channel tracks (F, C) at ``fps``; key times are scaled so the last key lands on the last frame.

    Returns the tracks and the key times after scaling (seconds).
    """
    t = np.array([k[0] for k in keys], dtype=np.float64)
    if t[0] != 0.0 or np.any(np.diff(t) <= 0):
        raise ValueError("key times must start at 0 and increase")
    nf = int(round(t[-1] * fps)) + 1
    t = t * ((nf - 1) / fps) / t[-1]
    y = np.stack([k[1].values for k in keys])
    spline = CubicHermiteSpline(t, y, _monotone_slopes(t, y), axis=0)
    frames = np.arange(nf) / fps
    out = spline(frames)
    out[0], out[-1] = y[0], y[-1]  # exact boundary poses
    return out, list(t)


# --- solve --------------------------------------------------------------------
def _euler(v: np.ndarray) -> Rotation:
    """(F, 3) yaw, pitch, roll -> Ry * Rx * Rz."""
    return Rotation.from_euler("YXZ", v)


def torso_frames(tracks: np.ndarray) -> tuple[dict[str, Rotation], dict[str, np.ndarray]]:
    """World rotations and positions of the trunk joints (Hips..Head, shoulders) for (F, C) tracks."""
    pel = tracks[:, _SLICES["pelvis"]]
    tor = tracks[:, _SLICES["torso"]]
    hd = tracks[:, _SLICES["head"]]
    rot: dict[str, Rotation] = {}
    pos: dict[str, np.ndarray] = {}
    rot["Hips"] = _euler(pel[:, 3:])
    pos["Hips"] = pel[:, :3]
    local = {
        "Spine": _euler(tor * _SPINE_SHARE), "Chest": _euler(tor * (1 - _SPINE_SHARE)),
        "Neck": _euler(hd * _NECK_SHARE), "Head": _euler(hd * (1 - _NECK_SHARE)),
    }
    for name, parent in (("Spine", "Hips"), ("Chest", "Spine"), ("Neck", "Chest"), ("Head", "Neck")):
        pos[name] = pos[parent] + rot[parent].apply(_OFF[IDX[name]])
        rot[name] = rot[parent] * local[name]
    for side in "LR":
        s = f"Shoulder_{side}"
        pos[s] = pos["Chest"] + rot["Chest"].apply(_OFF[IDX[s]])
        rot[s] = rot["Chest"]
        u = f"UpperArm_{side}"
        pos[u] = pos[s] + rot[s].apply(_OFF[IDX[u]])
    return rot, pos


def local_rotation(parent_world: Rotation, child_world: Rotation) -> np.ndarray:
    return (parent_world.inv() * child_world).as_quat()


def solve(tracks: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Local rotations (F, J, 4), translations (F, J, 3) and IK reach errors (m) per limb."""
    nf = tracks.shape[0]
    nj = len(NAMES)
    quats = np.tile([0.0, 0.0, 0.0, 1.0], (nf, nj, 1))
    trans = np.tile(_OFF, (nf, 1, 1))
    rot, pos = torso_frames(tracks)
    trans[:, 0] = pos["Hips"]
    quats[:, IDX["Hips"]] = rot["Hips"].as_quat()
    for name, parent in (("Spine", "Hips"), ("Chest", "Spine"), ("Neck", "Chest"), ("Head", "Neck")):
        quats[:, IDX[name]] = local_rotation(rot[parent], rot[name])
    errors: dict[str, np.ndarray] = {}
    for side in "LR":
        # leg: hip -> ankle target, knee toward its pole
        hip = f"UpperLeg_{side}"
        hip_pos = pos["Hips"] + rot["Hips"].apply(_OFF[IDX[hip]])
        foot = tracks[:, _SLICES[f"foot_{side}"]]
        thigh, shin, _, end = two_bone_ik(
            hip_pos, foot[:, :3], tracks[:, _SLICES[f"knee_{side}"]],
            _OFF[IDX[f"LowerLeg_{side}"]][1] * -1, _OFF[IDX[f"Foot_{side}"]][1] * -1,
        )
        errors[f"leg_{side}"] = np.linalg.norm(end - foot[:, :3], axis=-1)
        foot_rot = Rotation.from_euler("YX", foot[:, 3:5])
        quats[:, IDX[hip]] = local_rotation(rot["Hips"], thigh)
        quats[:, IDX[f"LowerLeg_{side}"]] = local_rotation(thigh, shin)
        quats[:, IDX[f"Foot_{side}"]] = local_rotation(shin, foot_rot)
        quats[:, IDX[f"Toes_{side}"]] = Rotation.from_euler("X", tracks[:, _SLICES[f"toe_{side}"]]).as_quat()
        # arm: shoulder -> fist target (chest frame), elbow toward its pole (chest frame)
        chest = rot["Chest"]
        target = pos["Chest"] + chest.apply(tracks[:, _SLICES[f"hand_{side}"]])
        pole = chest.apply(tracks[:, _SLICES[f"elbow_{side}"]])
        upper, fore, _, end = two_bone_ik(
            pos[f"UpperArm_{side}"], target, pole,
            -_OFF[IDX[f"LowerArm_{side}"]][1], -_OFF[IDX[f"Hand_{side}"]][1],
            rest_pole=(0.0, 0.0, -1.0),
        )
        errors[f"arm_{side}"] = np.linalg.norm(end - target, axis=-1)
        quats[:, IDX[f"UpperArm_{side}"]] = local_rotation(rot[f"Shoulder_{side}"], upper)
        quats[:, IDX[f"LowerArm_{side}"]] = local_rotation(upper, fore)
        # fist continues the forearm with a slight inward bend
        quats[:, IDX[f"Hand_{side}"]] = Rotation.from_euler("X", np.full((nf, 1), 10 * DEG)).as_quat()
    return quats, trans, errors
