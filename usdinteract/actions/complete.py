"""Graph completion: synthesised units where the library's action graph has holes.

Real libraries miss transitions (no stand-to-guard take) and locomotion in
some poses (no steps in guard), so a composed character that enters such a
pose can never leave it. :func:`complete_library` adds, from the library's
own frames:

- transitions between standard poses the graph does not connect (closest
  unit-end frame of one pose to closest unit-start frame of the other):
  every strongly connected component to and from the hub (the one with the
  most source units: stand and walk) and between components where attacks start;
- in-place steps and turns in fight poses (where attacks or reactions start)
  that have no locomotion of their own; walking forward and back is the
  legs of the library's own walk and step-back under the held pose's upper
  body (actions.layering) when it has them.

Each unit blends two source frames (per-joint slerp, smoothstep weights) over
a duration set so that no joint moves faster than ``SPEED_SHARE`` of the
fastest that joint moves anywhere in the source clips; feet planted in both
frames stay put, stepping one at a time where they must move (two-bone IK).
A strongly connected library with locomotion everywhere gets nothing.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import partial

import networkx as nx
import numpy as np

from ..motion.clip import MotionClip, yaw_rotation
from ..motion.fk import forward_kinematics
from ..motion.quat import qunit
from ..motion.skeleton import Skeleton
from .layering import concatenate_placed, layered_clip, legs, place
from .legs import leg_chain, pin_feet
from .library import MotionLibrary
from .poses import aligned_positions, pose_features, pose_joints, rms_distance
from .unit import ActionUnit

SYNTH_PREFIX = "synth_"
SOURCE_LABEL = "synthesized"  # MotionClip.source of a synthesised clip
SPEED_SHARE = 0.5        # of each joint's fastest source speed: the blend's peak speed
MIN_SECONDS = 0.6        # shortest synthesised unit
MAX_SECONDS = 3.0        # longest; a blend that would need more is too far to join
MAX_JOIN_RMS = 0.45      # m RMS over joints: poses further apart are not joined (lying vs standing)
MAX_HIPS_DROP = 0.25     # m of hips height between the joined frames
PLANT_HEIGHT = 0.05      # m above the clip's lowest foot height: a planted foot
STEP_LIFT = 0.06         # m a stepping foot clears the ground
STEP = 0.3               # m of an in-place step forward, back or to the side
TURN = np.radians(45.0)  # of an in-place turn
FIGHT_KINDS = frozenset({"attack", "reaction"})


class CompletionWarning(UserWarning):
    """Poses graph completion could not join; the library is still written."""


@dataclass
class Completion:
    """What :func:`complete_library` did: units added (name -> source units) and poses it could not join."""

    added: dict[str, list[str]]
    unjoined: list[tuple[str, str]]


def joint_speeds(clip: MotionClip) -> np.ndarray:
    """Fastest world speed (J,) of each joint over the clip, m/s."""
    p = clip.positions
    if len(p) < 2:
        return np.zeros(clip.skeleton.num_joints)
    return np.linalg.norm(np.diff(p, axis=0), axis=-1).max(axis=0) * clip.fps


def source_speed_range(library: MotionLibrary, skeleton: Skeleton) -> np.ndarray:
    """Per joint, the fastest speed (J,) in the library's source (not synthesised) clips of ``skeleton``."""
    speeds = [joint_speeds(c) for c in library.clips.values()
              if c.source != SOURCE_LABEL and c.skeleton.same_body(skeleton)]
    return np.max(speeds, axis=0) if speeds else np.zeros(skeleton.num_joints)


def _slerp(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Per-joint slerp of (J, 4) quaternions ``a`` -> ``b`` at weights (F,): (F, J, 4)."""
    b = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -b, b)
    dot = np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)
    omega = np.arccos(dot)
    s = np.sin(omega)
    small = s < 1e-6
    s = np.where(small, 1.0, s)
    wa = np.where(small, 1.0 - w[:, None], np.sin((1.0 - w[:, None]) * omega) / s)
    wb = np.where(small, w[:, None], np.sin(w[:, None] * omega) / s)
    q = wa[..., None] * a + wb[..., None] * b
    return qunit(q)


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _frame(clip: MotionClip, f: int) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """(local rotations, local translations, heading, hips ground point) of one frame."""
    return (clip.rotations[f].copy(), clip.translations[f].copy(), float(clip.headings()[f]),
            clip.root_positions()[f])


def _blend(clip_a: MotionClip, fa: int, clip_b: MotionClip, fb: int, n: int, *, turn: float = 0.0,
           shift: tuple[float, float] = (0.0, 0.0), name: str) -> MotionClip:
    """``n`` frames from frame ``fa`` of ``clip_a`` to frame ``fb`` of ``clip_b``.

    The end frame is placed where the start frame stands, facing its heading
    plus ``turn``, moved by ``shift`` (left, forward) in the start's heading
    frame; feet planted at both ends step there one at a time.
    """
    skel = clip_a.skeleton
    ra, ta, ha, ga = _frame(clip_a, fa)
    rb, tb, _, gb = _frame(clip_b, fb)
    # facing reads the head against its skeleton's rest pose, and takes may differ there: read B as A's
    hb = float(MotionClip("end", skel, rb[None], tb[None], fps=clip_a.fps).headings()[0])
    goal = ga + yaw_rotation(ha).apply(np.array([shift[0], 0.0, shift[1]]))[0]
    yaw = yaw_rotation(ha + turn - hb)[0]
    rb[0] = (yaw * _as_rot(rb[0])).as_quat()
    tb[0] = yaw.apply(tb[0] - gb) + goal
    t = np.linspace(0.0, 1.0, n)
    w = _smoothstep(t)
    rot = _slerp(ra, rb, w)
    trans = ta[None] + w[:, None, None] * (tb - ta)[None]
    hips = skel.roles.get("hips", 0)
    # the root may stand away from the body (a ground-level root): keep the hips on the straight path
    _, gp = forward_kinematics(skel, rot, trans)
    path = ga[None] + w[:, None] * (goal - ga)[None]
    drift = path - gp[:, hips]
    drift[:, 1] = 0.0
    trans[:, 0] += drift
    targets = _foot_targets(skel, clip_a, fa, (rb, tb), t)
    if targets:
        rot = pin_feet(skel, rot, trans, targets)
    return MotionClip(name=name, skeleton=skel, rotations=rot, translations=trans, fps=clip_a.fps,
                      source=SOURCE_LABEL)


def _as_rot(q: np.ndarray):
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q)


def _foot_targets(skel: Skeleton, clip_a: MotionClip, fa: int, end: tuple[np.ndarray, np.ndarray],
                  t: np.ndarray) -> dict[str, np.ndarray]:
    """Per planted side, the foot's path (F, 3): fixed, one step (left first, then right), fixed."""
    _, pa = forward_kinematics(skel, clip_a.rotations[fa:fa + 1], clip_a.translations[fa:fa + 1])
    _, pb = forward_kinematics(skel, end[0][None], end[1][None])
    sides = [s for s in ("l", "r") if leg_chain(skel, s) is not None]
    if not sides:
        return {}
    feet = [leg_chain(skel, s)[2] for s in sides]
    floor = float(clip_a.positions[:, feet, 1].min())
    out = {}
    windows = {"l": (0.1, 0.5), "r": (0.5, 0.9)}
    for side, foot in zip(sides, feet, strict=True):
        a, b = pa[0, foot], pb[0, foot]
        if a[1] > floor + PLANT_HEIGHT or b[1] > floor + PLANT_HEIGHT:
            continue
        lo, hi = windows[side]
        s = _smoothstep((t - lo) / (hi - lo))
        path = a[None] + s[:, None] * (b - a)[None]
        if np.linalg.norm((b - a)[[0, 2]]) > 0.02:
            path[:, 1] += STEP_LIFT * np.sin(np.pi * s)
        out[side] = path
    return out


def _duration(make, speed_limit: np.ndarray, fps: float, joints: np.ndarray) -> MotionClip | None:
    """The clip ``make(n)`` with the fewest frames keeping every pose joint under ``speed_limit``;
    None when even ``MAX_SECONDS`` moves some joint faster than the source ever does."""
    n = int(round(MIN_SECONDS * fps)) + 1
    longest = int(MAX_SECONDS * fps) + 1
    probe = make(int(round(fps)) + 1)
    ratio = np.max(joint_speeds(probe)[joints] / np.maximum(speed_limit[joints], 1e-6))
    n = max(n, int(np.ceil(ratio * fps)) + 1)
    for _ in range(6):
        clip = make(min(n, longest))
        over = float(np.max(joint_speeds(clip)[joints] / np.maximum(speed_limit[joints], 1e-6)))
        if over <= 1.0:
            return clip
        if n >= longest:
            break
        n = int(np.ceil(n * over * 1.05))
    # the source's own range (speed_limit is SPEED_SHARE of it) decides whether the unit may stay
    return clip if over * SPEED_SHARE <= 1.0 else None


def _boundaries(library: MotionLibrary, pose: str, *, ends: bool) -> list[tuple[str, str, int]]:
    """(unit, clip, frame) of every unit ending (``ends``) or starting in ``pose``."""
    units = [u for u in library.units if u.name not in library.synthesized and not u.name.startswith(SYNTH_PREFIX)]
    if ends:
        return [(u.name, u.clip, u.end) for u in units if u.end_pose == pose]
    return [(u.name, u.clip, u.start) for u in units if u.start_pose == pose]


def _closest(library: MotionLibrary, a: str, b: str) -> tuple[float, tuple, tuple] | None:
    """(distance, end boundary of ``a``, start boundary of ``b``) of the closest pair, None without both."""
    ea, sb = _boundaries(library, a, ends=True), _boundaries(library, b, ends=False)
    if not ea or not sb:
        return None
    fa = np.array([pose_features(library.clips[c], [f])[0] for _, c, f in ea])
    fb = np.array([pose_features(library.clips[c], [f])[0] for _, c, f in sb])
    d = rms_distance(fa[:, None], fb[None])
    i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    return float(d[i, j]), ea[i], sb[j]


def _hips_drop(library: MotionLibrary, a: tuple, b: tuple) -> float:
    ha = library.clips[a[1]].positions[a[2], library.clips[a[1]].skeleton.roles.get("hips", 0), 1]
    hb = library.clips[b[1]].positions[b[2], library.clips[b[1]].skeleton.roles.get("hips", 0), 1]
    return abs(float(ha - hb))


def _pose_skeleton(library: MotionLibrary, pose: str) -> Skeleton | None:
    for u in library.units:
        if u.start_pose == pose or u.end_pose == pose:
            return library.clips[u.clip].skeleton
    return None


def _add(library: MotionLibrary, clip: MotionClip, label: str, start_pose: str, end_pose: str,
         sources: list[str], added: dict[str, list[str]]) -> None:
    library.clips[clip.name] = clip
    library.units.append(ActionUnit(name=clip.name, label=label, clip=clip.name, start=0,
                                    end=clip.num_frames - 1, start_pose=start_pose, end_pose=end_pose))
    added[clip.name] = list(dict.fromkeys(sources))


def _units_in(library: MotionLibrary, comp: frozenset) -> list[ActionUnit]:
    return [u for u in library.units if u.start_pose in comp and u.end_pose in comp]


def _connect(library: MotionLibrary, poses: list[str], limit: np.ndarray, added: dict, unjoined: list) -> None:
    """Direct transitions among ``poses`` (one skeleton): every component to and from the hub (the
    component with the most source units), and between components where attacks start (guard to slash guard)."""
    g = library.graph().subgraph(poses)
    comps = sorted((frozenset(c) for c in nx.strongly_connected_components(g)), key=sorted)
    if len(comps) <= 1:
        return
    hub = max(comps, key=lambda c: sum(u.name not in added for u in _units_in(library, c)))
    fight = [c for c in comps if any(u.kind == "attack" and u.start_pose in c for u in library.units)]
    pairs = [p for c in comps if c is not hub for p in ((c, hub), (hub, c))]
    pairs += [(a, b) for a in fight for b in fight if a is not b and hub not in (a, b)]
    for ca, cb in pairs:
        if any(u.start_pose in ca and u.end_pose in cb for u in library.units):
            continue
        best = None
        for a in sorted(ca):
            for b in sorted(cb):
                found = _closest(library, a, b)
                if found is None or found[0] > MAX_JOIN_RMS or _hips_drop(library, found[1], found[2]) > MAX_HIPS_DROP:
                    continue
                if best is None or found[0] < best[0][0]:
                    best = (found, a, b)
        if best is None:
            if any(_boundaries(library, a, ends=True) for a in ca) and any(
                    _boundaries(library, b, ends=False) for b in cb):
                unjoined.append((min(ca), min(cb)))
            continue
        (_, (ua, ca_clip, fa), (ub, cb_clip, fb)), a, b = best
        name = f"{SYNTH_PREFIX}{a}_to_{b}"
        src_a, src_b = library.clips[ca_clip], library.clips[cb_clip]
        clip = _duration(partial(_blend, src_a, fa, src_b, fb, name=name), limit, library.fps,
                         pose_joints(src_a.skeleton))
        if clip is None:
            unjoined.append((a, b))
            continue
        _add(library, clip, "transition", a, b, [ua, ub], added)


LOCOMOTION_MOVES = {
    "walk": dict(shift=(0.0, STEP)),
    "step_back": dict(shift=(0.0, -STEP)),
    "sidestep": dict(shift=(STEP, 0.0)),
    "turn_left": dict(turn=TURN),
    "turn_right": dict(turn=-TURN),
}


LAYERED = ("walk", "step_back")  # moves made of another pose's legs when the library has them


def _layered(library: MotionLibrary, pose: str, held: ActionUnit, label: str, limit: np.ndarray,
             name: str) -> tuple[MotionClip, str] | None:
    """(clip, legs unit): the legs of the library's ``label`` unit closest in leg pose, under the upper body
    of ``held``'s last frame, blended in from and out to that frame (actions.layering); None without one."""
    clip, f = library.clips[held.clip], held.end
    skel = clip.skeleton
    cands = [u for u in library.units if u.label == label and u.start_pose == u.end_pose != pose
             and u.name not in library.synthesized and library.clips[u.clip].skeleton.same_body(skel)]
    if not cands:
        return None
    pj = pose_joints(skel)
    leg = np.isin(pj, legs(skel))
    ref = aligned_positions(clip, [f])[0][leg]
    dist = [float(np.sqrt(np.mean(np.sum((aligned_positions(library.clips[u.clip], [u.start])[0][leg] - ref) ** 2,
                                         axis=-1)))) for u in cands]
    u = cands[int(np.argmin(dist))]
    walk = layered_clip(library.clips[u.clip], u.start, u.end, clip, f, name=name, source=SOURCE_LABEL)
    enter = _duration(partial(_blend, clip, f, walk, 0, name=name), limit, library.fps, pj)
    if enter is None:
        return None
    walk = place(walk, 0, float(enter.headings()[-1]), enter.root_positions()[-1])
    leave = _duration(partial(_blend, walk, walk.num_frames - 1, clip, f, name=name), limit, library.fps, pj)
    if leave is None:
        return None
    return concatenate_placed(name, SOURCE_LABEL, enter, walk, leave), u.name


def _steps(library: MotionLibrary, poses: list[str], limit: np.ndarray, added: dict) -> None:
    """In-place steps and turns in fight poses without locomotion of their own."""
    for pose in poses:
        starting = [u for u in library.units if u.start_pose == pose]
        if not any(u.kind in FIGHT_KINDS for u in starting):
            continue
        have = {u.label for u in starting if u.kind == "locomotion" and u.end_pose == pose}
        # the held pose: a unit ending in it (idle first), standing where it ends
        ends = sorted((u for u in library.units if u.end_pose == pose), key=lambda u: (u.label != "idle", u.name))
        if not ends:
            continue
        src = ends[0]
        clip = library.clips[src.clip]
        for label, move in LOCOMOTION_MOVES.items():
            if label in have:
                continue
            name = f"{SYNTH_PREFIX}{pose}_{label}"
            made = _duration(partial(_blend, clip, src.end, clip, src.end, name=name, **move),
                             limit, library.fps, pose_joints(clip.skeleton))
            if made is None:
                continue
            _add(library, made, label, pose, pose, [src.name], added)
            if label in LAYERED:
                # the real legs too: longer strides patches may choose (locomotion planning takes the
                # first unit by name per label, the short in-place step above)
                lname = f"{name}_layered"
                found = _layered(library, pose, src, label, limit, lname)
                if found is not None:
                    _add(library, found[0], label, pose, pose, [src.name, found[1]], added)


def complete_library(library: MotionLibrary) -> Completion:
    """Add synthesised transitions and in-place locomotion to ``library`` (in place); see the module doc.

    Unit and clip names start with ``synth_``; the returned Completion maps
    each to the source units it was made from and lists the pose pairs that
    stay unjoined (too far apart to blend).
    """
    added: dict[str, list[str]] = {}
    unjoined: list[tuple[str, str]] = []
    groups: list[tuple[Skeleton, list[str]]] = []
    for pose in library.poses:
        skel = _pose_skeleton(library, pose)
        if skel is None:
            continue
        g = next((g for g in groups if g[0].same_body(skel)), None)
        if g is None:
            groups.append((skel, [pose]))
        else:
            g[1].append(pose)
    for skel, poses in groups:
        limit = SPEED_SHARE * source_speed_range(library, skel)
        _steps(library, poses, limit, added)
        _connect(library, poses, limit, added, unjoined)
    library.synthesized.update(added)
    if unjoined:
        pairs = ", ".join(f"{a} -> {b}" for a, b in unjoined)
        warnings.warn(f"graph completion cannot join poses {pairs}: their closest frames are too far apart to "
                      "blend (a body lying down and one standing, say); compose keeps characters in the "
                      "component they start in", CompletionWarning, stacklevel=2)
    return Completion(added=added, unjoined=unjoined)
