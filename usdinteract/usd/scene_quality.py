"""How well a written scene plays, measured from the stage through UsdSkel: foot skating against the library.

:func:`scene_skating` reads every character's joints (UsdSkel's skeleton
queries, value clips and placement resolved by USD itself) over the frames it
is visible, and the source clips (those of units graph completion did not
make) of the library the scene's events layer references under
``/Scene/Library``, and counts the frames a foot on the ground slides on the
metric of :mod:`usdinteract.actions.skating`. ``check`` warns when the scene
skates more than ``SKATING_RATIO`` times as often as its library's own clips.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel

from ..actions.skating import skating_counts
from ..motion.plants import feet_of_roles
from . import names as N
from . import schema as S
from .library_io import read_authored_unit
from .names import CHARACTERS, LIBRARY_REF
from .skel_io import joint_world_positions, recorded_roles, scene_skeletons, visible_frames
from .stage import authored

SKATING_RATIO = 1.1  # a composed scene may skate this many times as often as its library's own clips


@dataclass(frozen=True)
class SkatingMeasure:
    """(skating, contact) frame counts of a scene's characters and of its library's source clips."""

    scene: tuple[int, int]
    library: tuple[int, int]
    characters: int
    clips: int

    @property
    def scene_share(self) -> float:
        return self.scene[0] / self.scene[1] if self.scene[1] else 0.0

    @property
    def library_share(self) -> float:
        return self.library[0] / self.library[1] if self.library[1] else 0.0

    @property
    def ratio(self) -> float | None:
        """Scene share over library share (None when the library's clips never skate or touch the ground)."""
        return self.scene_share / self.library_share if self.library_share > 0 else None


def _feet(skel_prim: Usd.Prim) -> list[list[int]]:
    roles = recorded_roles(skel_prim)
    return list(feet_of_roles(roles).values()) if roles else []


def _counts(positions: np.ndarray, fps: float, feet: list[list[int]], shown: np.ndarray) -> tuple[int, int]:
    """skating_counts over each run of ``shown`` frames."""
    skate = contact = 0
    edges = np.diff(np.concatenate([[0], shown.astype(np.int8), [0]]))
    for a, b in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0], strict=True):
        s, c = skating_counts(positions[a:b], fps, feet)
        skate, contact = skate + s, contact + c
    return skate, contact


def _scene_counts(stage: Usd.Stage, frames: np.ndarray, fps: float, mpu: float) -> tuple[int, int, int]:
    cache, xf = UsdSkel.Cache(), UsdGeom.XformCache()
    skate = contact = n = 0
    for prim, skel_prim, query in scene_skeletons(stage, cache):
        feet = _feet(skel_prim)
        if not feet:
            continue
        shown = visible_frames(prim, frames)
        pos = joint_world_positions(query, skel_prim, frames, xf) * mpu
        s, c = _counts(pos, fps, feet, shown)
        skate, contact, n = skate + s, contact + c, n + 1
    return skate, contact, n


def _library_counts(stage: Usd.Stage, fps: float, mpu: float) -> tuple[int, int, int]:
    lib = stage.GetPrimAtPath(LIBRARY_REF)
    if not lib:
        return 0, 0, 0
    everything = Usd.TraverseInstanceProxies(Usd.PrimAllPrimsPredicate)  # the library is an abstract class here
    made: dict[str, bool] = {}
    for p in Usd.PrimRange(lib, everything):
        if p.GetTypeName() == S.ACTION_UNIT:
            anim = read_authored_unit(p).animation
            if anim:
                made[anim] = made.get(anim, False) or bool(authored(p, N.SYNTHESIZED, False))
    cache, xf = UsdSkel.Cache(), UsdGeom.XformCache()
    skate = contact = n = 0
    for anim, synthesized in sorted(made.items()):
        skel_prim = stage.GetPrimAtPath(anim).GetParent()
        root = skel_prim.GetParent()
        if synthesized or not skel_prim or not root.IsA(UsdSkel.Root):
            continue
        cache.Populate(UsdSkel.Root(root), everything)
        query = cache.GetSkelQuery(UsdSkel.Skeleton(skel_prim))
        feet = _feet(skel_prim)
        if not query or not query.GetAnimQuery() or not feet:
            continue
        times = np.array(query.GetAnimQuery().GetJointTransformTimeSamples())
        if len(times) < 2:
            continue
        pos = joint_world_positions(query, skel_prim, times, xf) * mpu
        s, c = skating_counts(pos, fps, feet)
        skate, contact, n = skate + s, contact + c, n + 1
    return skate, contact, n


def scene_skating(stage: Usd.Stage) -> SkatingMeasure | None:
    """Foot skating of a scene stage's characters against its library's source clips, or None when the stage
    has no characters or references no library."""
    if not stage.GetPrimAtPath(CHARACTERS) or not stage.GetPrimAtPath(LIBRARY_REF):
        return None
    fps = stage.GetTimeCodesPerSecond()
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    frames = np.arange(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)
    s, c, chars = _scene_counts(stage, frames, fps, mpu)
    ls, lc, clips = _library_counts(stage, fps, mpu)
    return SkatingMeasure((s, c), (ls, lc), chars, clips)


def skating_summary(m: SkatingMeasure) -> str:
    """One line: the scene's and the library's skating shares and their ratio."""
    ratio = f"{m.ratio:.2f} times" if m.ratio is not None else "(the library's clips do not skate)"
    return (f"feet skate in {m.scene_share:.1%} of contact frames ({m.scene[0]} of {m.scene[1]}, "
            f"{m.characters} characters), {ratio} the library's own clips ({m.library_share:.1%} over "
            f"{m.clips} source clips)")


__all__ = ["SKATING_RATIO", "SkatingMeasure", "scene_skating", "skating_summary"]
