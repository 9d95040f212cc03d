"""Strikes that land on the retargeted opponent: where each attack's effector meets the other character.

At an attack unit's key frame the source's effector (a fist, a foot) is
somewhere on its opponent: near the opponent's closest torso or head joint,
at an offset. On the retargeted pair that joint has moved (the opponent is
another size) and the attacker's limb is another length, so the effector
is driven, by two-bone IK over a short window around the key frame, to the
same offset from the opponent's retargeted joint, scaled by the opponent's
size. Where the composer stood the pair further apart for their sizes, the
offset is the library patch's (the placement shift taken out), so the blow
lands as it did there. Pure numpy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..actions.blend import smoothstep

STRIKE_WINDOW = 6  # frames on each side of a key frame over which the IK weight ramps
_HIT_ROLES = ("hips", "spine", "chest", "neck", "head")
_LIMBS = {"l_hand": ("l", "arm"), "r_hand": ("r", "arm"), "l_foot": ("l", "leg"), "r_foot": ("r", "leg")}


@dataclass(frozen=True)
class SegmentKey:
    """A played segment's attack: unit key frame, effector role and patch, in scene frames."""

    character: str
    frame: int
    effector: str
    patch: str


def library_attack_units(library) -> dict[str, tuple[int, str]]:
    """unit -> (key frame from the unit's first frame, effector role) of a MotionLibrary's attack units."""
    out = {}
    for u in library.units:
        clip = library.clips.get(u.clip)
        if u.key_frame is None or not u.effector or clip is None:
            continue
        roles = {clip.skeleton.joint_names[j]: r for r, j in clip.skeleton.roles.items()}
        if u.effector in roles:
            out[u.name] = (int(u.key_frame) - int(u.start), roles[u.effector])
    return out


def strike_keys(character: str, segments: Sequence[tuple[int, int, int, str]], units: dict[str, tuple[int, str]],
                segment_units: Sequence[str]) -> list[SegmentKey]:
    """Attack key frames of one character: ``segments`` (start, first, until, patch) playing ``segment_units``;
    ``units`` unit -> (key frame from the unit's first frame, effector role) for attack units only."""
    out = []
    for (start, first, until, patch), unit in zip(segments, segment_units, strict=True):
        if not patch or unit not in units:
            continue
        key, role = units[unit]
        f = start + key - first
        if role in _LIMBS and start <= f <= until:
            out.append(SegmentKey(character, int(f), role, patch))
    return out


def match_opponents(keys: Sequence[SegmentKey], events: Sequence[tuple[str, Sequence[str], int, int]]
                    ) -> list[tuple[SegmentKey, list[str]]]:
    """Each key with the other characters of the events of its patch that hold it at that frame."""
    out = []
    for k in keys:
        others = sorted({c for patch, chars, t0, t1 in events if patch == k.patch and k.character in chars
                         and t0 <= k.frame <= t1 for c in chars if c != k.character})
        if others:
            out.append((k, others))
    return out


def patch_space(key: SegmentKey, character: str, events: Sequence[tuple[str, Sequence[str], int, int]],
                shifts: dict[tuple[tuple[str, ...], int], dict[str, Sequence[float]]] | None
                ) -> tuple[np.ndarray, np.ndarray, float]:
    """How ``character`` of the event holding ``key`` sits in the library's patch: (where it started (x, z), its
    ground shift (x, z) for its size, its stride), from ``shifts`` (characters, start) -> character ->
    (dx, dz[, start x, start z, stride]) (the Scene's ``meta["body_shifts"]``); no shift, stride 1 when
    nothing was recorded. See :func:`to_patch_space`."""
    none = (np.zeros(2), np.zeros(2), 1.0)
    if not shifts:
        return none
    for patch, chars, t0, t1 in events:
        if patch == key.patch and key.character in chars and character in chars and t0 <= key.frame <= t1:
            got = shifts.get((tuple(chars), int(t0)))
            if got is None or character not in got:
                return none
            v = [float(x) for x in got[character]]
            if len(v) >= 5:
                return np.array(v[2:4]), np.array(v[:2]), v[4]
            return np.zeros(2), np.array(v[:2]), 1.0
    return none


def to_patch_space(points: np.ndarray, start: np.ndarray, shift: np.ndarray, stride: float) -> np.ndarray:
    """World points (..., 3) of a character placed as :func:`patch_space` says, where the library's patch has
    them: its size's shift taken out and its body (played ``stride`` times the library's, about where it
    started) brought back to the library's size."""
    p = np.array(points, dtype=np.float64, copy=True)
    p[..., [0, 2]] -= shift
    if stride != 1.0:
        origin = start - shift
        p[..., [0, 2]] = origin + (p[..., [0, 2]] - origin) / stride
        p[..., 1] /= stride
    return p


def hit_roles(*roles: dict[str, int]) -> list[str]:
    """The roles a strike can land near (torso and head) that every one of ``roles`` has."""
    return [r for r in _HIT_ROLES if all(r in rs for rs in roles)]


def strike_goal(effector_src: np.ndarray, opponent_src: np.ndarray, opponent_tgt: np.ndarray,
                src_joints: list[int], tgt_joints: list[int], size_ratio: float) -> tuple[np.ndarray, float]:
    """Goal (3,) for the attacker's effector, and the source contact distance (m).

    The source effector's nearest opponent joint (among ``src_joints``,
    paired with ``tgt_joints``) and its offset from it; the goal is that
    offset, times ``size_ratio``, from the opponent's retargeted joint.
    """
    d = np.linalg.norm(opponent_src[src_joints] - effector_src, axis=-1)
    k = int(np.argmin(d))
    goal = opponent_tgt[tgt_joints[k]] + (effector_src - opponent_src[src_joints[k]]) * size_ratio
    return goal, float(d[k])


def window_weights(frames: int, key: int, window: int = STRIKE_WINDOW) -> np.ndarray:
    """(frames,) weight 1 at ``key`` falling smoothly to 0 ``window`` frames away."""
    t = np.arange(frames)
    return smoothstep(np.clip(1.0 - np.abs(t - key) / (window + 1.0), 0.0, 1.0))


def limb_of(effector: str) -> tuple[str, str]:
    """('l'|'r', 'arm'|'leg') of an effector role."""
    return _LIMBS[effector]


__all__ = ["STRIKE_WINDOW", "SegmentKey", "hit_roles", "library_attack_units", "limb_of", "match_opponents", "patch_space",
           "strike_goal", "to_patch_space", "strike_keys", "window_weights"]
