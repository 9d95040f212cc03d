"""The built-in keyframed fighter library: one humanoid and a boxing/kicking repertoire.

Every unit is keyed in the character's local frame (root at the origin facing
+Z, left = +X) from rig controls (see :mod:`builtin_rig`): pelvis trajectory,
torso and head bends, ankle targets and fist targets, solved with two-bone IK,
so planted feet stay exactly where they were keyed. All units start and end in
the guard pose ``GUARD`` (knockdown ends and getup starts in the lying pose
``DOWN``); locomotion units end in the guard carried by their root motion.

The guard is a bladed orthodox stance: left foot forward, pelvis yawed 25 deg
to the right of the facing direction. Note that
:func:`usdinteract.motion.clip.heading_angles`, which measures heading from the
hip and shoulder lines, therefore reads the guard as facing about -30 deg; the
offset is the same in every guard frame, so poses cluster and launch parameters
(measured from the effector) stay consistent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..motion.clip import MotionClip
from .builtin_rig import _SLICES, Pose, builtin_skeleton, sample_keys, solve, torso_frames
from .library import MotionLibrary
from .unit import ActionUnit

__all__ = [
    "BUILTIN_LABELS", "DOWN", "GUARD", "builtin_clips", "builtin_library", "builtin_skeleton", "builtin_units",
]

BUILTIN_LABELS = (
    "idle", "walk", "step_back", "sidestep", "turn_left", "turn_right", "jab", "straight",
    "low_kick", "high_kick", "avoid", "dodge", "hit_head", "hit_body", "knockdown", "getup",
)

_TOE = np.array([0.0, -0.06, 0.13])  # Toes_* offset from the ankle


def _guard() -> Pose:
    p = Pose().set(pelvis=[0.0, 0.90, 0.0, -25.0, 6.0, 0.0], torso=[-5.0, 8.0, 0.0], head=[30.0, -12.0, 0.0])
    p = p.plant("L", 0.11, 0.21, -10.0).plant("R", -0.13, -0.21, -40.0)
    p = p.set(elbow_L=[0.5, -1.0, -0.2], elbow_R=[-0.5, -1.0, -0.2])
    return p.aim("L", (0.07, 1.40, 0.36)).aim("R", (-0.08, 1.40, 0.25))


def _down() -> Pose:
    p = Pose().set(pelvis=[0.0, 0.10, 0.0, 0.0, -86.0, 0.0], torso=[0.0, -4.0, 0.0], head=[0.0, 14.0, 0.0])
    for side, x in (("L", 0.16), ("R", -0.15)):
        p = p.set(**{f"foot_{side}": [x, 0.09, 0.80, 0.0, -70.0], f"toe_{side}": 0.0,
                     f"knee_{side}": [0.3 if side == "L" else -0.3, 1.0, 0.2]})
    p = p.set(elbow_L=[1.0, 0.0, 0.3], elbow_R=[-1.0, 0.0, 0.3])
    return p.aim("L", (0.32, 0.09, -0.22)).aim("R", (-0.30, 0.09, -0.28))


GUARD = _guard()
DOWN = _down()


def _blend(a: Pose, b: Pose, w: float) -> Pose:
    return Pose((1.0 - w) * a.values + w * b.values)


def _lift(p: Pose, side: str, h: float) -> Pose:
    return p.add(**{f"foot_{side}": [0.0, h, 0.0, 0.0, 0.0]})


def _chest_z(p: Pose) -> float:
    return float(torso_frames(p.values[None])[1]["Chest"][0, 2])


def _reach(p: Pose, side: str, x: float, y: float, ahead: float) -> Pose:
    """Fist at (x, y) and ``ahead`` metres in front of this pose's chest."""
    return p.aim(side, (x, y, _chest_z(p) + ahead))


def _pivot(p: Pose, side: str, heel_deg: float, dyaw_deg: float = 0.0) -> Pose:
    """Raise the heel / turn the foot about the ball (Toes joint stays put)."""
    f = p[f"foot_{side}"]
    toe = f[:3] + Rotation.from_euler("YX", f[3:5]).apply(_TOE)
    yaw = f[3] + np.radians(dyaw_deg)
    pitch = np.radians(heel_deg)
    ankle = toe - Rotation.from_euler("YX", [yaw, pitch]).apply(_TOE)
    return p.set(**{f"foot_{side}": [*ankle, np.degrees(yaw), heel_deg], f"toe_{side}": -heel_deg})


def _step(keys: list[tuple[float, Pose]], t_mid: float, t_end: float, end: Pose, side: str, lift: float) -> None:
    """Append a step: mid-swing key (foot raised) then the landing key."""
    keys.append((t_mid, _lift(_blend(keys[-1][1], end, 0.5), side, lift)))
    keys.append((t_end, end))


@dataclass
class _Spec:
    label: str
    keys: list[tuple[float, Pose]]
    key_time: float | None = None
    effector: str | None = None


# --- locomotion ------------------------------------------------------------------
def _shuffle(label: str, dx: float, dz: float, first: str, count: int, period: float) -> _Spec:
    """Guard steps: ``first`` foot steps, the other follows, ``count`` times by (dx, dz)."""
    second = "R" if first == "L" else "L"
    g = GUARD
    keys: list[tuple[float, Pose]] = [(0.0, g)]
    for i in range(count):
        t0 = i * period
        base = g.moved(i * dx, i * dz, 0.0)
        nxt = g.moved((i + 1) * dx, (i + 1) * dz, 0.0)
        # half-way: leading foot landed, pelvis half across and a touch lower
        half = _blend(base, nxt, 0.5).add(pelvis=[0.0, -0.025, 0.0, 0.0, 0.0, 0.0])
        half = _copy_feet(half, nxt, first, base, second)
        _step(keys, t0 + 0.25 * period, t0 + 0.5 * period, half, first, 0.05)
        _step(keys, t0 + 0.75 * period, t0 + period, nxt, second, 0.05)
    return _Spec(label, keys)


def _copy_feet(p: Pose, a: Pose, side_a: str, b: Pose, side_b: str) -> Pose:
    """``p`` with ``side_a`` foot controls from ``a`` and ``side_b`` foot controls from ``b``."""
    out = p.copy()
    for src, side in ((a, side_a), (b, side_b)):
        for ch in (f"foot_{side}", f"toe_{side}", f"knee_{side}"):
            out.values[_SLICES[ch]] = src.values[_SLICES[ch]]
    return out


def _turn(label: str, angle: float) -> _Spec:
    g = GUARD
    end = g.moved(0.0, 0.0, angle)
    first, second = ("L", "R") if angle > 0 else ("R", "L")
    half = _copy_feet(_blend(g, end, 0.5), end, first, g, second)
    keys: list[tuple[float, Pose]] = [(0.0, g)]
    _step(keys, 0.22, 0.45, half, first, 0.05)
    _step(keys, 0.72, 1.0, end, second, 0.05)
    return _Spec(label, keys)


def _idle() -> _Spec:
    g = GUARD
    dip = g.add(pelvis=[0.0, -0.02, 0.0, 0.0, 1.0, 0.0], torso=[0.0, 2.0, 0.0], head=[0.0, -2.0, 0.0])
    dip = dip.aim("L", g.fist("L") + [0.0, -0.015, 0.0]).aim("R", g.fist("R") + [0.0, -0.015, 0.0])
    up = g.add(pelvis=[0.0, 0.005, 0.0, 1.5, -0.5, 0.0])
    up = up.aim("L", g.fist("L")).aim("R", g.fist("R"))
    keys = [(0.0, g), (0.35, dip), (0.7, up), (1.05, dip), (1.5, g)]
    return _Spec("idle", keys)


# --- attacks ---------------------------------------------------------------------
def _jab() -> _Spec:
    g = GUARD
    load = g.add(pelvis=[0.0, -0.005, 0.015, -2.0, 1.0, 0.0])
    hit = g.add(pelvis=[0.0, -0.015, 0.05, -8.0, 4.0, 0.0], torso=[-8.0, 4.0, 0.0], head=[10.0, 2.0, 0.0])
    hit = _reach(hit.set(elbow_L=[0.6, -1.0, 0.0]), "L", 0.03, 1.47, 0.62)
    back = _blend(hit, g, 0.45)
    return _Spec("jab", [(0.0, g), (0.08, load), (0.2, hit), (0.3, back), (0.5, g)], 0.2, "Hand_L")


def _straight() -> _Spec:
    g = GUARD
    load = g.add(pelvis=[0.0, -0.01, 0.0, -6.0, 0.0, 0.0], torso=[-4.0, 0.0, 0.0])
    hit = g.add(pelvis=[0.0, -0.03, 0.08, 38.0, 8.0, 0.0], torso=[16.0, 8.0, 0.0], head=[-45.0, 0.0, 0.0])
    hit = _pivot(hit, "R", 28.0, 25.0)
    hit = hit.set(elbow_R=[-0.6, -1.0, 0.0])
    hit = _reach(hit, "R", -0.01, 1.46, 0.68).aim("L", (0.13, 1.42, _chest_z(hit) + 0.18))
    back = _pivot(_blend(hit, g, 0.45), "R", 10.0)
    return _Spec("straight", [(0.0, g), (0.1, load), (0.26, hit), (0.38, back), (0.6, g)], 0.26, "Hand_R")


def _kick(high: bool) -> _Spec:
    g = GUARD
    t = (0.0, 0.12, 0.32, 0.56, 0.77, 0.95, 1.12) if high else (0.0, 0.12, 0.28, 0.45, 0.65, 0.8, 1.0)
    load = g.add(pelvis=[0.05, -0.01, 0.04, 10.0, 0.0, 0.0])
    load = _pivot(load, "R", 25.0)
    if high:
        chamber = g.add(pelvis=[0.07, 0.02, 0.07, 60.0, -4.0, -12.0], torso=[5.0, -6.0, 6.0], head=[-50.0, 5.0, 0.0])
        chamber = chamber.set(foot_R=[-0.36, 0.84, 0.04, 40.0, 40.0], knee_R=[0.2, 0.6, 0.8])
        hit = g.add(pelvis=[0.09, 0.05, 0.06, 100.0, -6.0, -30.0], torso=[5.0, -8.0, 14.0], head=[-75.0, 8.0, 10.0])
        hit = hit.set(foot_R=[0.20, 1.50, 0.66, 90.0, 45.0], knee_R=[1.0, 0.3, -0.3])
        sup_turn = 70.0
    else:
        chamber = g.add(pelvis=[0.06, -0.01, 0.06, 35.0, 0.0, -4.0], torso=[5.0, -3.0, 3.0], head=[-35.0, 0.0, 0.0])
        chamber = chamber.set(foot_R=[-0.32, 0.46, -0.02, 30.0, 35.0], knee_R=[0.1, 0.2, 1.0])
        hit = g.add(pelvis=[0.07, -0.02, 0.08, 70.0, 0.0, -10.0], torso=[5.0, -5.0, 6.0], head=[-55.0, 0.0, 5.0])
        hit = hit.set(foot_R=[0.12, 0.50, 0.56, 90.0, 40.0], knee_R=[0.9, 0.4, -0.1])
        sup_turn = 45.0
    chamber = _pivot(chamber, "L", 8.0, sup_turn * 0.6).set(toe_R=0.0)
    hit = _pivot(hit, "L", 10.0, sup_turn).set(toe_R=0.0)
    # rear arm drops out to the side against the hip turn, lead fist guards the face
    chamber = chamber.set(hand_R=[-0.16, 0.08, 0.22], elbow_R=[-1.0, -0.6, 0.0])
    hit = hit.set(hand_R=[-0.30, -0.12 if high else 0.0, 0.18], elbow_R=[-1.0, -0.5, 0.0])
    # recoil along the way in (knee still turned over), then set the foot down
    recoil = _blend(hit, chamber, 0.9).set(knee_R=[0.4, 0.6, 0.7])
    down = _blend(chamber, g, 0.6).set(knee_R=[-0.3, 0.2, 1.0])
    down = down.set(foot_R=g["foot_R"] + [-0.04, 0.12, 0.06, 10.0, 20.0])
    keys = [(t[0], g), (t[1], load), (t[2], chamber), (t[3], hit), (t[4], recoil), (t[5], down), (t[6], g)]
    return _Spec("high_kick" if high else "low_kick", keys, t[3], "Foot_R")


# --- reactions -------------------------------------------------------------------
def _avoid() -> _Spec:
    g = GUARD
    back = g.add(pelvis=[0.0, -0.06, -0.11, 4.0, -10.0, 0.0], torso=[0.0, -16.0, 0.0], head=[0.0, 4.0, 0.0])
    hold = g.add(pelvis=[0.0, -0.055, -0.10, 3.0, -8.0, 0.0], torso=[0.0, -13.0, 0.0], head=[0.0, 3.0, 0.0])
    return _Spec("avoid", [(0.0, g), (0.28, back), (0.45, hold), (0.8, g)], 0.28, "Head")


def _dodge() -> _Spec:
    g = GUARD
    slip = g.add(pelvis=[-0.04, -0.11, 0.02, -5.0, 10.0, 8.0], torso=[-5.0, 10.0, 12.0], head=[0.0, 0.0, -12.0])
    hold = _blend(slip, g, 0.15)
    return _Spec("dodge", [(0.0, g), (0.25, slip), (0.4, hold), (0.7, g)], 0.25, "Head")


def _flinch(p: Pose, fist_back: float = 0.0) -> Pose:
    """Fists knocked loose: a little wider and lower in the chest frame."""
    out = p.copy()
    for side, sx in (("L", 1.0), ("R", -1.0)):
        v = p[f"hand_{side}"] + [0.06 * sx, -0.05, fist_back]
        out = out.set(**{f"hand_{side}": v})
    return out


def _hit_head() -> _Spec:
    g = GUARD
    contact = g.add(head=[0.0, -4.0, 0.0])
    snap = _flinch(g.add(pelvis=[0.0, -0.01, -0.05, 0.0, -6.0, 0.0], torso=[4.0, -10.0, 0.0],
                         head=[-10.0, -32.0, 8.0]))
    end = g.moved(0.0, -0.25, 0.0)
    lean = _flinch(g.add(pelvis=[0.0, -0.04, -0.16, 0.0, -10.0, 0.0], torso=[4.0, -18.0, 0.0],
                         head=[-5.0, -15.0, 4.0]))
    lean = _copy_feet(lean, end, "R", g, "L")
    recover = _copy_feet(_blend(lean, end, 0.6), end, "L", end, "R")
    keys: list[tuple[float, Pose]] = [(0.0, g), (0.07, contact), (0.17, snap)]
    _step(keys, 0.25, 0.38, lean, "R", 0.04)
    _step(keys, 0.48, 0.58, recover, "L", 0.04)
    keys.append((0.85, end))
    return _Spec("hit_head", keys, 0.07, "Head")


def _hit_body() -> _Spec:
    g = GUARD
    contact = g.add(torso=[0.0, 3.0, 0.0])
    fold = g.add(pelvis=[0.0, -0.07, -0.08, 0.0, 14.0, 0.0], torso=[0.0, 32.0, 0.0], head=[0.0, 0.0, 0.0])
    fold = fold.aim("L", (0.08, 1.05, 0.20)).aim("R", (-0.08, 1.08, 0.16))
    end = g.moved(0.0, -0.22, 0.0)
    bent = _copy_feet(fold.add(pelvis=[0.0, 0.0, -0.1, 0.0, -2.0, 0.0], torso=[0.0, -4.0, 0.0]), end, "R", g, "L")
    bent = bent.aim("L", (0.08, 1.05, 0.12)).aim("R", (-0.08, 1.08, 0.06))
    rise = _copy_feet(_blend(bent, end, 0.6), end, "L", end, "R")
    keys: list[tuple[float, Pose]] = [(0.0, g), (0.07, contact), (0.22, fold)]
    _step(keys, 0.32, 0.42, bent, "R", 0.04)
    _step(keys, 0.55, 0.65, rise, "L", 0.04)
    keys.append((0.9, end))
    return _Spec("hit_body", keys, 0.07, "Chest")


def _knockdown() -> _Spec:
    g = GUARD
    end = DOWN.moved(0.0, -0.85, 0.0)
    contact = g.add(head=[0.0, -5.0, 0.0])
    snap = _flinch(g.add(pelvis=[0.0, 0.0, -0.06, 5.0, -8.0, 0.0], torso=[5.0, -14.0, 0.0], head=[-5.0, -35.0, 5.0]),
                   -0.05)
    stagger = g.add(pelvis=[0.0, -0.06, -0.30, 15.0, -12.0, 0.0], torso=[5.0, -15.0, 0.0], head=[0.0, -20.0, 0.0])
    stagger = _flinch(stagger.plant("R", -0.14, -0.58, -30.0), -0.08)
    buckle = stagger.set(pelvis=[0.0, 0.48, -0.58, 10.0, -22.0, 0.0], torso=[0.0, 10.0, 0.0], head=[0.0, 10.0, 0.0])
    buckle = buckle.plant("L", 0.14, -0.08, -5.0).set(foot_R=[-0.14, 0.12, -0.32, -20.0, -20.0])
    buckle = buckle.set(knee_R=[-0.2, 0.7, 1.0], knee_L=[0.2, 0.7, 1.0])
    buckle = buckle.aim("L", (0.30, 0.55, -0.55)).aim("R", (-0.30, 0.55, -0.62))
    sit = buckle.set(pelvis=[0.0, 0.12, -0.78, 5.0, -50.0, 0.0], torso=[0.0, 12.0, 0.0], head=[0.0, 20.0, 0.0])
    sit = sit.set(foot_L=[0.15, 0.09, -0.10, 0.0, -30.0], foot_R=[-0.15, 0.12, -0.16, -5.0, -30.0])
    sit = sit.set(knee_L=[0.2, 1.0, 0.4], knee_R=[-0.2, 1.0, 0.4])
    sit = sit.aim("L", (0.32, 0.12, -0.95)).aim("R", (-0.32, 0.12, -1.0))
    lie = _blend(sit, end, 0.75)
    keys = [(0.0, g), (0.07, contact), (0.2, snap), (0.42, stagger), (0.65, buckle), (0.86, sit), (1.05, lie),
            (1.3, end)]
    return _Spec("knockdown", keys, 0.07, "Head")


def _getup() -> _Spec:
    end = GUARD.moved(0.0, 0.30, 0.0)
    d = DOWN
    situp = d.set(pelvis=[0.0, 0.11, 0.02, 0.0, -35.0, 0.0], torso=[0.0, 12.0, 0.0], head=[0.0, 10.0, 0.0])
    situp = situp.plant("L", 0.15, 0.50, 0.0).plant("R", -0.14, 0.38, -10.0)
    situp = situp.set(knee_L=[0.3, 1.0, 0.5], knee_R=[-0.3, 1.0, 0.5], elbow_R=[-1.0, 0.0, -0.5])
    situp = situp.aim("R", (-0.30, 0.09, -0.22)).aim("L", (0.22, 0.55, 0.30))
    post = situp.set(pelvis=[-0.04, 0.30, 0.14, -10.0, 5.0, 8.0], torso=[0.0, 25.0, 0.0], head=[0.0, -5.0, 0.0])
    post = post.plant("R", -0.13, 0.12, -30.0)
    post = post.aim("R", (-0.30, 0.16, 0.02)).aim("L", (0.20, 0.65, 0.45))
    crouch = end.set(pelvis=[0.0, 0.56, 0.34, -15.0, 28.0, 0.0], torso=[-5.0, 22.0, 0.0], head=[25.0, -30.0, 0.0])
    crouch = crouch.aim("L", (0.12, 1.05, 0.75)).aim("R", (-0.08, 1.05, 0.62))
    rise = _blend(crouch, end, 0.65)
    keys: list[tuple[float, Pose]] = [(0.0, d), (0.38, situp)]
    _step(keys, 0.58, 0.75, post, "R", 0.05)
    keys += [(1.1, crouch), (1.45, rise), (1.8, end)]
    return _Spec("getup", keys)


def _specs() -> list[_Spec]:
    return [
        _idle(),
        _shuffle("walk", 0.0, 0.25, "L", 3, 0.4),
        _shuffle("step_back", 0.0, -0.20, "R", 2, 0.4),
        _shuffle("sidestep", 0.20, 0.0, "L", 2, 0.4),
        _turn("turn_left", 60.0),
        _turn("turn_right", -60.0),
        _jab(), _straight(), _kick(False), _kick(True),
        _avoid(), _dodge(), _hit_head(), _hit_body(), _knockdown(), _getup(),
    ]


# --- public API --------------------------------------------------------------------
def builtin_clips(fps: float = 30.0) -> dict[str, MotionClip]:
    """One clip per built-in action unit (``builtin_<label>``), sampled at ``fps``."""
    skel = builtin_skeleton()
    clips: dict[str, MotionClip] = {}
    for spec in _specs():
        tracks, times = sample_keys(spec.keys, fps)
        quats, trans, errors = solve(tracks)
        meta = {"label": spec.label, "ik_error": {k: float(v.max()) for k, v in errors.items()}}
        if spec.key_time is not None:
            idx = [k[0] for k in spec.keys].index(spec.key_time)
            meta["key_frame"] = int(round(times[idx] * fps))
            meta["effector"] = spec.effector
        name = f"builtin_{spec.label}"
        clips[name] = MotionClip(name=name, skeleton=skel, rotations=quats, translations=trans, fps=fps,
                                 source="builtin", meta=meta)
    return clips


def builtin_units(clips: dict[str, MotionClip]) -> list[ActionUnit]:
    """One action unit per built-in clip, covering all its frames."""
    units = []
    for name, clip in clips.items():
        label = clip.meta.get("label", name.removeprefix("builtin_"))
        units.append(ActionUnit(name=name, label=label, clip=name, start=0, end=clip.num_frames - 1,
                                key_frame=clip.meta.get("key_frame"), effector=clip.meta.get("effector")))
    return units


def builtin_library(fps: float = 30.0) -> MotionLibrary:
    """The built-in fighter library: clips and units (standard poses are clustered later)."""
    clips = builtin_clips(fps)
    return MotionLibrary(clips=clips, units=builtin_units(clips), fps=fps, name="Builtin")

