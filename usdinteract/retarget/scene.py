"""A whole scene retargeted: every character onto its asset at its height, strikes landing on opponents.

Two passes over the characters: the first transfers each one's motion (feet
planted), the second drives every attack's effector onto its opponent's
retargeted body at the key frame (:mod:`.strikes`). Pure numpy; the USD
reading and writing are in :mod:`usdinteract.usd.retarget_io`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..motion.fk import forward_kinematics
from ..motion.skeleton import Skeleton
from .reach import reach_targets
from .strikes import (
    hit_roles,
    limb_of,
    match_opponents,
    patch_space,
    strike_goal,
    strike_keys,
    to_patch_space,
    window_weights,
)
from .transfer import RetargetedMotion, Retargeter


@dataclass
class SourceCharacter:
    """One scene character's played motion on the library skeleton: local rotations (F, J, 4) and
    translations (F, J, 3) with the ground placement in the roots; ``segments`` (start, first, until, patch)
    of ``segment_units``, as the writer recorded them. ``size``: the library body was played scaled by it as a
    whole (a character composed with longer strides), its translations already so."""

    key: str
    name: str
    skeleton: Skeleton
    rotations: np.ndarray
    translations: np.ndarray
    segment_units: list[str] = field(default_factory=list)
    segments: list[tuple[int, int, int, str]] = field(default_factory=list)
    size: float = 1.0


@dataclass
class StrikeContact:
    """One strike's contact distance (m) to the opponent's nearest torso/head joint: the source's, scaled by
    the opponent's size (what the retarget should give), and the retargeted one before and after IK."""

    attacker: str
    frame: int
    effector: str
    source: float
    expected: float
    before: float
    after: float


@dataclass
class RetargetedScene:
    """Key -> retargeted motion, the strikes' contacts, and each character's size (standing height ratio
    times its height factor) relative to the library skeleton."""

    motions: dict[str, RetargetedMotion]
    contacts: list[StrikeContact]
    sizes: dict[str, float]


def _skeleton_key(sk: Skeleton) -> tuple:
    return tuple(sk.joint_names), tuple(int(p) for p in sk.parents)


def retarget_scene(characters: Sequence[SourceCharacter], targets: Sequence[Skeleton], assignment: Sequence[int],
                   heights: Sequence[float], fps: float, attack_units: dict[str, tuple[int, str]] | None = None,
                   events: Sequence[tuple[str, Sequence[str], int, int]] = (), strikes: bool = True,
                   plant: bool = True,
                   shifts: dict[tuple[tuple[str, ...], int], dict[str, np.ndarray]] | None = None) -> RetargetedScene:
    """Retarget every character onto ``targets[assignment[i]]`` scaled by ``heights[i]``.

    ``attack_units`` unit -> (key frame from the unit's first frame, effector
    role) and ``events`` (patch, character names, start, end) feed the strike
    IK (skipped when ``strikes`` is False or they are missing); ``shifts``
    (event characters, start) -> character -> ground shift (x, z) the
    composer gave it for its size[, where it started (x, z) and its stride]
    (the Scene's ``meta["body_shifts"]``): the strike IK reproduces each
    blow's contact of the library's patch, scaled by the opponent's size.
    """
    retargeters: dict[tuple, Retargeter] = {}
    motions: dict[str, RetargetedMotion] = {}
    src_world: dict[str, np.ndarray] = {}
    sizes: dict[str, float] = {}
    by_name = {c.name: c for c in characters}
    for c, a, h in zip(characters, assignment, heights, strict=True):
        key = (_skeleton_key(c.skeleton), int(a))
        if key not in retargeters:
            retargeters[key] = Retargeter(c.skeleton, targets[int(a)])
        rt = retargeters[key]
        sq, sp = forward_kinematics(c.skeleton, c.rotations, c.translations)
        motions[c.key] = rt.transfer_world(sq, sp, fps, float(h), plant=plant, source_size=c.size)
        src_world[c.name] = sp
        sizes[c.name] = rt.body_scale * float(h)
    contacts: list[StrikeContact] = []
    if strikes and attack_units:
        keys = [k for c in characters for k in strike_keys(c.name, c.segments, attack_units, c.segment_units)]
        plans: dict[str, list] = {}
        for k, others in match_opponents(keys, events):
            plans.setdefault(k.character, []).append((k, [o for o in others if o in by_name]))
        for name, items in plans.items():
            c = by_name[name]
            m = motions[c.key]
            _, before = forward_kinematics(m.skeleton, m.rotations, m.translations)
            rot = m.rotations
            for k, others in items:
                if not others:
                    continue
                side, limb = limb_of(k.effector)
                # the blow as the library's patch has it: each body's size, shift and strides taken out
                s_eff = to_patch_space(src_world[name][k.frame, c.skeleton.roles[k.effector]],
                                       *patch_space(k, name, events, shifts))
                best = None
                for o in others:
                    oc, om = by_name[o], motions[by_name[o].key]
                    roles = hit_roles(oc.skeleton.roles, om.skeleton.roles)
                    sj = [oc.skeleton.roles[r] for r in roles]
                    tj = [om.skeleton.roles[r] for r in roles]
                    _, op = forward_kinematics(om.skeleton, om.rotations[k.frame:k.frame + 1],
                                               om.translations[k.frame:k.frame + 1])
                    o_src = to_patch_space(src_world[o][k.frame], *patch_space(k, o, events, shifts))
                    goal, dist = strike_goal(s_eff, o_src, op[0], sj, tj, sizes[o])
                    if best is None or dist < best[1]:
                        best = (goal, dist, op[0], tj, sizes[o])
                goal, dist, op, tj, size = best
                eff = m.skeleton.roles[k.effector]
                w = window_weights(len(rot), k.frame)
                goals = before[:, eff] + (goal - before[k.frame, eff])
                rot = reach_targets(m.skeleton, rot, m.translations, side, limb, goals, w)
                _, after = forward_kinematics(m.skeleton, rot[k.frame:k.frame + 1], m.translations[k.frame:k.frame + 1])
                contacts.append(StrikeContact(
                    name, k.frame, k.effector, dist, dist * size,
                    float(np.linalg.norm(op[tj] - before[k.frame, eff], axis=-1).min()),
                    float(np.linalg.norm(op[tj] - after[0, eff], axis=-1).min())))
            m.rotations = rot
    return RetargetedScene(motions, contacts, sizes)


__all__ = ["RetargetedScene", "SourceCharacter", "StrikeContact", "retarget_scene"]
