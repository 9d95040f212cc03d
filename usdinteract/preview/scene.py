"""Joint world positions of every Skeleton of any UsdSkel stage, per frame, in project units.

Reading goes through ``UsdSkel.Cache`` and skeleton queries
(``usd.skel_io.skeleton_queries`` / ``joint_world_positions``, the walk the
scene reader shares) so bindings (``skel:animationSource`` inherited from the
SkelRoot), Xforms above the SkelRoot and instancing all resolve the way USD
itself resolves them; the result is converted to metres and Y up from the
stage's ``metersPerUnit`` and ``upAxis``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from ..errors import UsdInteractError
from ..usd.skel_io import joint_world_positions, skeleton_queries

# Capsule radius (m) per body part; matched on the child joint name of a bone.
_HEAD_RADIUS = 0.11
_RADII: list[tuple[str, float]] = [
    (r"head", 0.07),
    (r"neck", 0.055),
    (r"hip|pelvis|spine|chest|abdomen|torso|back|thorax|clav|collar|shoulder(?!.*arm)", 0.12),
    (r"upleg|upperleg|thigh|femur", 0.075),
    (r"leg|shin|calf|knee|tibia", 0.06),
    (r"foot|ankle|toe|ball", 0.045),
    (r"upperarm|(^|[^e])arm$|humerus", 0.05),
    (r"forearm|lowerarm|elbow|radius", 0.042),
    (r"hand|wrist|finger|thumb|index|middle|ring|pinky", 0.035),
]
_DEFAULT_RADIUS = 0.05


@dataclass
class CharacterTrack:
    """One skeleton's joint world positions over the frame range.

    ``positions`` is (F, J, 3) in metres, Y up; ``bones`` (B, 2) are
    (parent, child) joint indices, ``radii`` (B,) their capsule radii; ``head``
    is the joint that gets a sphere, or -1.
    """

    path: str
    joint_names: list[str]
    parents: np.ndarray
    positions: np.ndarray
    bones: np.ndarray
    radii: np.ndarray
    head: int
    head_radius: float = _HEAD_RADIUS


@dataclass
class SceneTracks:
    """Every character of a stage sampled at ``frames`` (time codes)."""

    stage_path: str
    frames: np.ndarray
    fps: float
    characters: list[CharacterTrack]

    def all_positions(self) -> np.ndarray:
        """(F, sum J, 3) joint positions of every character side by side."""
        if not self.characters:
            return np.zeros((len(self.frames), 0, 3))
        return np.concatenate([c.positions for c in self.characters], axis=1)


def _bone_radius(name: str) -> float:
    n = name.lower().split("/")[-1]
    for pat, r in _RADII:
        if re.search(pat, n):
            return r
    return _DEFAULT_RADIUS


def _bones(names: list[str], parents: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Bones parent->child and radii, scaled to the skeleton's size; the head joint."""
    bones = np.array([(p, j) for j, p in enumerate(parents) if p >= 0], dtype=np.int64).reshape(-1, 2)
    radii = np.array([_bone_radius(names[j]) for _, j in bones], dtype=np.float64) * scale
    head = -1
    for j, n in enumerate(names):
        if re.search(r"head$", n.lower().split("/")[-1].replace("_end", "")):
            head = j
            break
    return bones, radii, head


def _up_to_y(stage: Usd.Stage) -> np.ndarray:
    """3x3 (row-vector) rotation taking the stage's up axis to +Y."""
    if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z:
        # rotate -90 deg about X: (x, y, z) -> (x, z, -y), right-handed kept
        return np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    return np.eye(3)


def open_stage(stage_path: str | Path) -> Usd.Stage:
    """Open a stage or raise a one-line UsdInteractError naming the file."""
    p = Path(stage_path)
    if not p.exists():
        raise UsdInteractError("no such stage", where=p)
    try:
        stage = Usd.Stage.Open(str(p))
    except Exception as exc:  # pxr raises Tf.ErrorException with a multi-line text
        first = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise UsdInteractError(f"cannot open stage: {first}", where=p) from None
    if stage is None:
        raise UsdInteractError("cannot open stage", where=p)
    return stage


def stage_frame_range(stage: Usd.Stage, queries: list[UsdSkel.SkeletonQuery]) -> tuple[int, int] | None:
    """(first, last) whole frames of the stage: its start..end time codes, else the animations' sample span.

    None when neither is known (an unanimated stage: every frame looks the same).
    """
    if stage.HasAuthoredTimeCodeRange():
        a, b = stage.GetStartTimeCode(), stage.GetEndTimeCode()
        return int(np.floor(a)), int(np.floor(b))
    lo, hi = np.inf, -np.inf
    for q in queries:
        aq = q.GetAnimQuery()
        if aq:
            times = aq.GetJointTransformTimeSamples()
            if times:
                lo, hi = min(lo, min(times)), max(hi, max(times))
    if not np.isfinite(lo):
        return None
    return int(np.floor(lo)), int(np.floor(hi))


def _default_frames(stage: Usd.Stage, queries: list[UsdSkel.SkeletonQuery]) -> np.ndarray:
    rng = stage_frame_range(stage, queries)
    if rng is None:
        return np.array([0])
    return np.arange(rng[0], rng[1] + 1)


def read_scene(
    stage: Usd.Stage | str | Path,
    frames: tuple[int, int] | np.ndarray | None = None,
    under: str | None = None,
) -> SceneTracks:
    """Joint world positions of every Skeleton on ``stage`` (or below prim ``under``).

    ``frames`` is an inclusive (first, last) time-code range, which must lie
    within the stage's (``stage_frame_range``), or an explicit array of time
    codes; by default the stage's start..end time codes (or the span of the
    animations' samples).
    """
    if not isinstance(stage, Usd.Stage):
        stage = open_stage(stage)
    where = stage.GetRootLayer().identifier
    cache = UsdSkel.Cache()
    pairs = skeleton_queries(stage, cache, Sdf.Path(under) if under else None)
    queries = [q for _, q in pairs]
    if frames is None:
        times = _default_frames(stage, queries)
    elif isinstance(frames, tuple):
        a, b = frames
        if b < a:
            raise UsdInteractError(f"empty frame range {a}:{b}", where=where)
        rng = stage_frame_range(stage, queries) if queries else None
        if rng is not None and (a < rng[0] or b > rng[1]):
            raise UsdInteractError(f"frames {a}:{b} are outside the stage's frames {rng[0]}:{rng[1]}", where=where)
        times = np.arange(int(a), int(b) + 1)
    else:
        times = np.asarray(frames)
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    rot = _up_to_y(stage) * mpu
    xf = UsdGeom.XformCache()
    chars: list[CharacterTrack] = []
    for skel_prim, q in pairs:
        topo = q.GetTopology()
        parents = np.asarray(topo.GetParentIndices(), dtype=np.int64)
        names = [str(t) for t in q.GetJointOrder()]
        pos = joint_world_positions(q, skel_prim, times, xf) @ rot
        # Scale capsule radii with the skeleton: a child-sized rig gets thinner limbs.
        height = float(np.ptp(pos[0], axis=0).max()) if len(names) else 1.7
        scale = float(np.clip(height / 1.7, 0.3, 3.0)) if height > 1e-6 else 1.0
        bones, radii, head = _bones(names, parents, scale)
        chars.append(CharacterTrack(
            path=str(skel_prim.GetPath()), joint_names=names, parents=parents,
            positions=pos, bones=bones, radii=radii, head=head, head_radius=_HEAD_RADIUS * scale,
        ))
    return SceneTracks(stage_path=where, frames=times, fps=float(stage.GetTimeCodesPerSecond()), characters=chars)

