"""Hits that land, read from a written stage: the attacking joint's distance to the struck region's bones.

For every hit reaction of a library's patches (PatchActor prims, their units
and baked UsdSkel animation) or of a composed scene (its events: which patch,
which characters, when; the characters' joints through UsdSkel), the distance
at the attack's key frame from the attacking joint to the nearest bone of the
struck region (patches.strikes). Annotations (labels, kinds, effectors, key
frames) come from the ActionUnit prims the actors play; in a scene those are
the library's, composed under the events layer's library reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from ..motion.skeleton import Skeleton
from ..patches.patterns import MAX_CHARACTERS
from ..patches.strikes import (
    HIT_REACH,
    MISS_LABELS,
    bone_distance,
    hit_pairings,
    is_hit,
    joint_role,
    strike_region,
    struck_bones,
)
from . import names as N
from . import schema as S
from .library_io import read_authored_unit
from .patches_io import played_units
from .skel_io import joint_world_positions, recorded_roles, skeleton_queries
from .stage import authored, object_name


@dataclass(frozen=True)
class Strike:
    """One attack answered by a hit reaction, measured at the attack's key frame (time code ``time``)."""

    where: str          # the InteractionPatch or InteractionEvent prim
    patch: str
    attacker: str       # actor or character prim
    defender: str
    attack: str         # unit names
    reaction: str
    label: str          # the reaction's label
    region: str         # 'head' or 'body'
    time: float
    distance: float     # m; inf when the struck region has no bones

    @property
    def lands(self) -> bool:
        return self.distance <= HIT_REACH


@dataclass(frozen=True)
class _Unit:
    name: str
    label: str
    kind: str
    key: int            # key frame relative to the unit's start (-1: none)
    effector: str | None
    role: str | None    # the effector's role on the unit's own skeleton: finds it on a retargeted character


def _effector_role(stage: Usd.Stage, animation: str | None, effector: str | None) -> str | None:
    """The role of a unit's effector (a joint name or role) on the Skeleton its animation belongs to."""
    if not effector or not animation:
        return None
    anim = stage.GetPrimAtPath(animation)
    skel = anim.GetParent() if anim else None
    roles = recorded_roles(skel)
    if not roles:
        return None
    if effector in roles:
        return effector
    names = authored(skel, N.JOINT_NAMES)
    names = [str(n) for n in names] if names is not None else []
    j = names.index(effector) if effector in names else -1
    return next((r for r, i in roles.items() if i == j), None)


def _unit(stage: Usd.Stage, path: Sdf.Path, cache: dict) -> _Unit | None:
    if path not in cache:
        prim = stage.GetPrimAtPath(path)
        if not prim:
            cache[path] = None
        else:
            u = read_authored_unit(prim)
            eff = authored(prim, N.EFFECTOR) or authored(prim, N.LAUNCH_EFFECTOR)
            key = u.key_frame - u.start if u.key_frame is not None and u.start is not None else -1
            eff = str(eff) if eff else None
            cache[path] = _Unit(object_name(prim), u.label or "", u.kind or "", int(key), eff,
                                _effector_role(stage, u.animation, eff))
    return cache[path]


class _Bodies:
    """Skeleton (parents, names, roles) and joint positions of the characters of one stage, by prim path."""

    def __init__(self, stage: Usd.Stage) -> None:
        self.stage = stage
        self.cache = UsdSkel.Cache()
        self.xf = UsdGeom.XformCache()
        self.scale = UsdGeom.GetStageMetersPerUnit(stage)
        self._found: dict[Sdf.Path, tuple | None] = {}

    def get(self, root: Sdf.Path) -> tuple | None:
        if root not in self._found:
            qs = skeleton_queries(self.stage, self.cache, under=root)
            if not qs:
                self._found[root] = None
            else:
                prim, q = qs[0]
                tokens = [str(t) for t in q.GetJointOrder()]
                names = authored(prim, N.JOINT_NAMES)
                names = [str(n) for n in names] if names is not None and len(names) == len(tokens) \
                    else [t.split("/")[-1] for t in tokens]
                roles = recorded_roles(prim)
                parents = np.asarray(q.GetTopology().GetParentIndices(), dtype=np.int64)
                skel = Skeleton(names, parents, np.zeros((len(names), 3)), roles=roles)
                self._found[root] = (prim, q, skel, {r: struck_bones(skel, r) for r in ("head", "body", "miss")})
        return self._found[root]

    def joints(self, root: Sdf.Path, time: float) -> np.ndarray:
        prim, q, _skel, _bones = self._found[root]
        return joint_world_positions(q, prim, [time], self.xf)[0] * self.scale


def _joint(skel: Skeleton, name: str | None) -> int:
    """The joint an annotation names (a joint name or a role) in ``skel`` (-1: none)."""
    if not name:
        return -1
    try:
        return skel.index(name)
    except KeyError:
        return -1


def _measure(stage, bodies: _Bodies, where: str, patch: Usd.Prim, roots: dict[int, Sdf.Path], t0: float, fps: float,
             units: dict, played: dict[int, set] | None = None, end: float | None = None,
             misses: bool = False) -> list[Strike]:
    """The strikes of one patch whose actor ``k`` is the character at ``roots[k]``, patch time 0 at ``t0``."""
    plans: dict[int, list[tuple[_Unit, float]]] = {}
    for k in roots:
        actor = patch.GetChild(N.actor_name(k))
        got = played_units(actor) if actor else None
        if got is None:
            return []
        plan = [(_unit(stage, p, units), st) for p, st in got]
        if any(u is None for u, _ in plan):
            return []
        plans[k] = plan
    entries = []
    for e in authored(patch, N.PATTERN, []):
        c, _, label = str(e).partition(":")
        if c.strip().isdigit():
            entries.append((int(c), label))
    kinds = {k: [u.kind for u, _ in plan] for k, plan in plans.items()}
    out = []
    answered = MISS_LABELS.__contains__ if misses else is_hit
    for ca, ka, cd, kd, label in hit_pairings(entries, kinds, answered):
        if ca not in plans or cd not in plans or ka >= len(plans[ca]) or kd >= len(plans[cd]):
            continue
        (att, sa), (rea, sd) = plans[ca][ka], plans[cd][kd]
        if att.key < 0 or not att.effector:
            continue
        fa, fd = t0 + round(sa * fps), t0 + round(sd * fps)
        if played is not None and ((att.name, fa) not in played.get(ca, set())
                                   or (rea.name, fd) not in played.get(cd, set())):
            continue    # taken over by a later event before it played: nothing was struck
        t = float(fa + att.key)
        if end is not None and t > end:
            continue
        a, d = bodies.get(roots[ca]), bodies.get(roots[cd])
        if a is None or d is None:
            continue
        j = _joint(a[2], att.role) if att.role else -1
        j = j if j >= 0 else _joint(a[2], att.effector)
        if j < 0:
            continue
        region = "miss" if misses else strike_region(label, rea.role or joint_role(d[2], rea.effector))
        dist = float(bone_distance(bodies.joints(roots[ca], t)[j], bodies.joints(roots[cd], t), d[3][region]))
        out.append(Strike(where, object_name(patch), str(roots[ca]), str(roots[cd]), att.name, rea.name, label,
                          region, t, dist))
    return out


def patch_strikes(stage: Usd.Stage, misses: bool = False) -> list[Strike]:
    """Every hit of the stage's InteractionPatch prims (a library's patches layer or an exported patch).

    ``misses``: instead every evaded blow (avoid, dodge, block), measured to the partner's nearest target joint
    (head, chest, hips, knees) as the search's miss band is.
    """
    bodies, units = _Bodies(stage), {}
    out = []
    for patch in (p for p in stage.Traverse() if p.GetTypeName() == S.INTERACTION_PATCH):
        fps = float(authored(patch, N.FPS, stage.GetTimeCodesPerSecond()))
        roots = {}
        for k in range(1, MAX_CHARACTERS + 1):
            actor = patch.GetChild(N.actor_name(k))
            if not actor:
                break
            roots[k] = actor.GetPath().AppendChild(N.CHARACTER)
        out.extend(_measure(stage, bodies, str(patch.GetPath()), patch, roots, 0.0, fps, units, misses=misses))
    return out


def _segments(stage: Usd.Stage, char: Sdf.Path) -> set | None:
    """(unit name, start frame) of every segment the writer recorded on a character's animation."""
    prim = stage.GetPrimAtPath(char)
    srcs = list(UsdSkel.BindingAPI(prim).GetAnimationSourceRel().GetTargets()) if prim else []
    anim = stage.GetPrimAtPath(srcs[0]) if srcs else None
    units, starts = authored(anim, N.SEGMENT_UNITS), authored(anim, N.SEGMENT_STARTS)
    if units is None or starts is None:
        return None
    return {(str(u), int(s)) for u, s in zip(units, starts, strict=False)}


def scene_strikes(stage: Usd.Stage, misses: bool = False) -> list[Strike]:
    """Every hit that plays in a composed scene: its events' patches (through the events layer's library
    reference) on the event's characters, skipping attacks a later event took over before they played
    (``misses``: every evaded blow instead)."""
    bodies, units = _Bodies(stage), {}
    fps = stage.GetTimeCodesPerSecond()
    end = stage.GetEndTimeCode()
    segments: dict[Sdf.Path, set | None] = {}
    out = []
    for ev in (p for p in stage.Traverse() if p.GetTypeName() == S.INTERACTION_EVENT):
        rel = ev.GetRelationship(N.EVENT_PATCH)
        targets = rel.GetTargets() if rel else []
        patch = stage.GetPrimAtPath(targets[0]) if targets else None
        t0 = authored(ev, N.START_TIME)
        crel = ev.GetRelationship(N.EVENT_CHARACTERS)
        chars = crel.GetTargets() if crel else []
        if not patch or t0 is None or not chars:
            continue
        roots = dict(enumerate(chars, start=1))
        played = {}
        for k, c in roots.items():
            if c not in segments:
                segments[c] = _segments(stage, c)
            if segments[c] is not None:
                played[k] = segments[c]
        out.extend(_measure(stage, bodies, str(ev.GetPath()), patch, roots, float(t0), fps, units,
                            played if len(played) == len(roots) else None, end, misses))
    return out


def stage_strikes(path: str | Path, misses: bool = False) -> list[Strike]:
    """The hits (``misses``: evaded blows) of a library's patches or of a composed scene, by file."""
    stage = Usd.Stage.Open(str(path))
    if stage.GetPrimAtPath(N.CHARACTERS):
        return scene_strikes(stage, misses)
    return patch_strikes(stage, misses)


def landing_share(strikes: list[Strike]) -> float | None:
    """Share of the hits whose blow lands within HIT_REACH of the struck bones (None: no hits)."""
    return float(np.mean([s.lands for s in strikes])) if strikes else None
