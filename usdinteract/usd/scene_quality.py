"""How well a written scene plays, measured from the stage through UsdSkel: foot skating against the library.

:func:`scene_skating` reads every character's joints (UsdSkel's skeleton
queries, value clips and placement resolved by USD itself) over the frames it
is visible, and the source clips (those of units graph completion did not
make) of the library the scene's events layer references under
``/Scene/Library``, and counts the frames a foot on the ground slides on the
metric of :mod:`usdinteract.actions.skating`. ``check`` warns when the scene
skates more than ``SKATING_RATIO`` times as often as its library's own clips.

UsdSkel answers one pose of one skeleton per call (about 0.1 s per
character-minute), so reading a 10,000-character battle in full would take
half an hour. A scene of more poses than the budget (``SKATING_POSES``) is
measured on pairs of consecutive frames (what a slide is measured on) spread
evenly over every character's frames, each character's pairs shifted by its
own phase so that together they cover every frame phase: every character
counts, and the share comes out within a few per cent of the full read.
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
SKATING_POSES = 200_000  # poses read by default (about 10 s); a scene of fewer is read in full
_GOLDEN = 0.6180339887498949   # successive characters' phases, as far apart as they can be


@dataclass(frozen=True)
class SkatingMeasure:
    """(skating, contact) frame counts of a scene's characters and of its library's source clips."""

    scene: tuple[int, int]
    library: tuple[int, int]
    characters: int
    clips: int
    poses: int = 0           # the scene's poses read (characters x frames measured)
    of: int = 0              # ... of all its characters' frames

    @property
    def sampled(self) -> bool:
        """Was the scene measured on frame pairs, not every frame?"""
        return self.poses < self.of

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


def frame_pairs(frames: np.ndarray, pairs: int, phase: float) -> tuple[np.ndarray, np.ndarray]:
    """``pairs`` (frame, next frame) of ``frames`` (consecutive) spread evenly, shifted by ``phase`` (0..1) of their
    spacing, as rows to read (2 per pair) and which rows and their next are a pair; every frame when ``pairs``
    would cover half of them or more."""
    n = len(frames)
    if 2 * pairs >= n:
        return frames, np.ones(max(n - 1, 0), bool)
    first = ((np.arange(pairs) + phase) * ((n - 1) / pairs)).astype(np.int64)   # distinct: spacing >= 2
    rows = frames[np.stack([first, first + 1], axis=1).ravel()]
    steps = np.zeros(2 * pairs - 1, bool)
    steps[::2] = True
    return rows, steps


def _scene_counts(stage: Usd.Stage, frames: np.ndarray, fps: float, mpu: float, poses: int | None
                  ) -> tuple[int, int, int, int]:
    cache, xf = UsdSkel.Cache(), UsdGeom.XformCache()
    found = [(prim, skel_prim, query, _feet(skel_prim)) for prim, skel_prim, query in scene_skeletons(stage, cache)]
    found = [f for f in found if f[3]]
    pairs = len(frames) if poses is None else max(poses // max(2 * len(found), 1), 1)
    skate = contact = read = 0
    for i, (prim, skel_prim, query, feet) in enumerate(found):
        rows, steps = frame_pairs(frames, pairs, (i * _GOLDEN) % 1.0)
        shown = visible_frames(prim, rows)
        pos = joint_world_positions(query, skel_prim, rows, xf) * mpu
        s, c = skating_counts(pos, fps, feet, steps & shown[:-1] & shown[1:])
        skate, contact, read = skate + s, contact + c, read + len(rows)
    return skate, contact, len(found), read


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


def scene_skating(stage: Usd.Stage, poses: int | None = SKATING_POSES) -> SkatingMeasure | None:
    """Foot skating of a scene stage's characters against its library's source clips, or None when the stage
    has no characters or references no library; read on about ``poses`` of the characters' poses (frame pairs
    spread over every character: see the module), or on every frame with None."""
    if poses is not None and poses < 1:
        raise ValueError(f"poses to read must be at least 1 (None: every frame), not {poses}")
    if not stage.GetPrimAtPath(CHARACTERS) or not stage.GetPrimAtPath(LIBRARY_REF):
        return None
    fps = stage.GetTimeCodesPerSecond()
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    frames = np.arange(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)
    s, c, chars, read = _scene_counts(stage, frames, fps, mpu, poses)
    ls, lc, clips = _library_counts(stage, fps, mpu)
    return SkatingMeasure((s, c), (ls, lc), chars, clips, read, chars * len(frames))


def skating_summary(m: SkatingMeasure) -> str:
    """One line: the scene's and the library's skating shares and their ratio."""
    ratio = f"{m.ratio:.2f} times" if m.ratio is not None else "(the library's clips do not skate)"
    read = f"; {m.poses} of their {m.of} poses read, as frame pairs spread over every character" if m.sampled else ""
    return (f"feet skate in {m.scene_share:.1%} of contact frames ({m.scene[0]} of {m.scene[1]}, "
            f"{m.characters} characters{read}), {ratio} the library's own clips ({m.library_share:.1%} over "
            f"{m.clips} source clips)")


__all__ = ["SKATING_POSES", "SKATING_RATIO", "SkatingMeasure", "frame_pairs", "scene_skating", "skating_summary"]
