"""Where a blow lands: the struck region's bones and the attacking joint's distance to them (pure numpy).

A hit reaction (``hit_head``, ``hit_body``, ``knockdown``, ``fall``, any
``hit_*``) plays only where the blow reaches: at the attack's key frame the
attacking joint must be within ``HIT_REACH`` of a bone (a parent-child
segment) of the struck region (the search asks for ``LAND_DISTANCE``, a
little less, see ``BLEND_SLACK``). ``hit_head`` strikes the head and neck; other
hits strike any bone but the head; ``knockdown`` and ``fall`` strike the
head when the reaction unit's annotated effector (the joint that takes the
blow, e.g. the built-in knockdown's ``Head``) is the head or neck, else the body.
The patch search, the composer and ``usdinteract check`` all use these definitions.
"""

from __future__ import annotations

import numpy as np

from ..motion.skeleton import Skeleton

HIT_REACH = 0.15       # m; the measure: a blow farther than this from every bone of the struck region misses
# Playback blends each unit change over a few frames; a reaction that starts 2 frames before the blow (the
# built-in hit_head after a walk or an earlier unit) plays up to 7 mm off the baked patch. The search and the
# composer keep this much in hand so a composed scene's hits still land within HIT_REACH.
BLEND_SLACK = 0.01     # m
LAND_DISTANCE = HIT_REACH - BLEND_SLACK   # m; the search's hard constraint
LAND_SHARE = 0.97      # share of hits that must land in a library's patches and in a scene
HIT_LABELS = frozenset({"hit_head", "hit_body", "knockdown", "fall"})
HEAD_ROLES = ("head", "neck")


MISS_LABELS = frozenset({"avoid", "dodge", "block"})   # the blow passes close but misses (search MISS_BAND)
MISS_TARGETS = ("head", "chest", "hips", "l_knee", "r_knee")   # the search's BODY_TARGETS


def is_hit(label: str) -> bool:
    """Whether a reaction label is a blow taken (its attack must land)."""
    return label in HIT_LABELS or label.startswith("hit_")


def strike_region(label: str, struck_role: str | None = None) -> str:
    """'head' or 'body': the region a hit reaction takes the blow on.

    ``struck_role`` is the role of the reaction unit's annotated effector,
    used for reactions that do not say where (knockdown, fall).
    """
    if label == "hit_head":
        return "head"
    if label in ("knockdown", "fall") or not label.startswith("hit_"):
        return "head" if struck_role in HEAD_ROLES else "body"
    return "body"


def joint_role(skeleton: Skeleton, name_or_role: str | None) -> str | None:
    """The semantic role of a joint given by name or role (None if it has none)."""
    if not name_or_role:
        return None
    if name_or_role in skeleton.roles:
        return name_or_role
    try:
        j = skeleton.index(name_or_role)
    except KeyError:
        return None
    return next((r for r, i in skeleton.roles.items() if i == j), None)


def _descendants(parents: np.ndarray, j: int) -> set[int]:
    out = {j}
    for k in range(len(parents)):      # parents come first, so one pass finds every descendant
        if parents[k] in out:
            out.add(k)
    return out


def head_bones(skeleton: Skeleton) -> list[tuple[int, int]]:
    """The head's bones: from the head joint down to its descendants, or the bone ending at a leaf head."""
    par = skeleton.parents
    head = skeleton.roles.get("head")
    if head is None:
        return []
    below = _descendants(par, head)
    bones = [(int(par[k]), k) for k in sorted(below) if k != head]
    if not bones and par[head] >= 0:
        bones = [(int(par[head]), head)]
    return bones


def struck_bones(skeleton: Skeleton, region: str) -> np.ndarray:
    """(B, 2) parent-child joint indices of the struck region ('head': head and neck; 'body': all but the head;
    'miss': the joints an evaded blow passes close to, as zero-length bones, MISS_TARGETS as the search scores)."""
    par = skeleton.parents
    if region == "miss":
        roles = skeleton.roles
        joints = {roles.get(r, roles.get("spine")) if r == "chest" else roles.get(r) for r in MISS_TARGETS}
        return np.asarray([(j, j) for j in sorted(j for j in joints if j is not None)], dtype=np.int64).reshape(-1, 2)
    head = head_bones(skeleton)
    if region == "head":
        bones = set(head)
        neck, h = skeleton.roles.get("neck"), skeleton.roles.get("head")
        if neck is not None and h is not None:
            j = h
            while j >= 0 and j != neck:       # the chain from the neck up to the head
                if par[j] >= 0:
                    bones.add((int(par[j]), j))
                j = int(par[j])
            if j != neck:                     # the neck is not above the head: only the head's bones
                bones = set(head)
        out = sorted(bones)
    else:
        drop = set(head)
        out = [(int(par[k]), k) for k in range(len(par)) if par[k] >= 0 and (int(par[k]), k) not in drop]
    return np.asarray(out, dtype=np.int64).reshape(-1, 2)


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` to segments ``ab``, broadcast over leading axes (last axis xyz)."""
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + ab * t[..., None]), axis=-1)


def bone_distance(point: np.ndarray, positions: np.ndarray, bones: np.ndarray) -> np.ndarray:
    """Distance from ``point`` (..., 3) to the nearest of ``bones`` (B, 2) of joint ``positions`` (..., J, 3).

    Infinite when there are no bones.
    """
    if len(bones) == 0:
        return np.full(np.shape(point)[:-1], np.inf)
    a = positions[..., bones[:, 0], :]
    b = positions[..., bones[:, 1], :]
    return np.min(point_segment_distance(np.asarray(point)[..., None, :], a, b), axis=-1)


def hit_pairings(entries, kinds: dict[int, list[str]], answered=is_hit) -> list[tuple[int, int, int, int, str]]:
    """(attacker, attack index, defender, reaction index, label) of every attack answered by a hit reaction
    (or by any reaction label ``answered`` accepts, e.g. ``MISS_LABELS.__contains__``).

    As the search pairs them: an attack with the next reaction of another
    character, not taken by an earlier attack, before the attacker attacks
    again; indices count each character's own entries. ``kinds`` lists each
    character's unit kinds in play order.
    """
    count: dict[int, int] = {}
    occ = []
    for c, _label in entries:
        occ.append((c, count.get(c, 0)))
        count[c] = count.get(c, 0) + 1
    used, out = set(), []
    for i, (c, k) in enumerate(occ):
        if kinds.get(c, [])[k:k + 1] != ["attack"]:
            continue
        for j in range(i + 1, len(occ)):
            c2, k2 = occ[j]
            kind2 = kinds.get(c2, [])[k2:k2 + 1]
            if c2 != c and kind2 == ["reaction"] and (c2, k2) not in used:
                used.add((c2, k2))
                if answered(entries[j][1]):
                    out.append((c, k, c2, k2, entries[j][1]))
                break
            if c2 == c and kind2 == ["attack"]:
                break
    return out


def pattern_shortfalls(patterns, found, top_k: int | None = None) -> list[str]:
    """One line per pattern that gave fewer patches than asked, saying why (hits that cannot land or not)."""
    got: dict[str, int] = {}
    for patch in found:
        got[patch.pattern] = got.get(patch.pattern, 0) + 1
    lines = []
    for p in patterns:
        want, n = top_k or p.top_k, got.get(p.name, 0)
        if n >= want:
            continue
        where = f" ({p.source}:{p.line})" if p.source and p.line else ""
        if any(is_hit(label) for _c, label in p.entries):
            why = f"no other placement lands its blows within {LAND_DISTANCE:g} m of the struck bones"
        else:
            why = "no other placement passes the hard constraints"
        lines.append(f"pattern {p.name!r}{where}: {n} of {want} patches; {why}")
    return lines
