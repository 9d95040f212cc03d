"""The library stage: a root layer sublayering one layer per pipeline stage.

``LIB.usda`` (defaultPrim /Library) sublayers, strongest first,
``LIB_connectivity.usdc``, ``LIB_patches.usda``, ``LIB_actions.usda`` and
``LIB_motion.usdc`` (whichever exist; paths relative to the root). The motion
layer is binary crate (heavy arrays), the others text. Regenerating one
stage's layer (:func:`replace_sublayer`) leaves the others untouched.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdSkel, Vt

from ..actions.library import MotionLibrary
from ..actions.unit import ActionUnit, LaunchParams, StandardPose
from ..atomic import atomic_dir_outputs
from ..errors import SchemaError, UsdInteractError
from ..motion.clip import MotionClip
from . import names as N
from . import schema as S
from .bodies import author_character_body, author_shared_bodies
from .looks import LOOKS, author_palette
from .skel_io import author_clip, read_own_clip
from .stage import (
    attr,
    authored,
    define_prim,
    object_name,
    open_stage,
    rel,
    save_layer_as,
    set_layer_metadata,
    unique_names,
)

VT = Sdf.ValueTypeNames

# Sublayer kinds, strongest first, and their file extension.
# The connectivity table is columnar and large (1 M entries: 30 MB, 0.15 s as crate vs 75 MB, 4.5 s as text).
LAYER_KINDS: dict[str, str] = {"connectivity": "usdc", "patches": "usda", "actions": "usda", "motion": "usdc"}
LIBRARY_BODIES = f"{N.LIBRARY}/Bodies"  # class: one shared body per skeleton, referenced by clips and actors
LIBRARY_LOOKS = f"{N.LIBRARY}/{LOOKS}"  # the palette's first colours: clips and actor 1, actor 2


def layer_path(root_path: str | Path, kind: str) -> Path:
    """File of one stage layer next to the root: ``LIB.usda`` -> ``LIB_<kind>.<ext>``."""
    if kind not in LAYER_KINDS:
        raise ValueError(f"unknown layer kind {kind!r}; one of {', '.join(LAYER_KINDS)}")
    root_path = Path(root_path)
    return root_path.with_name(f"{root_path.stem}_{kind}.{LAYER_KINDS[kind]}")


def clip_prim_path(clip_name: str, names: dict[str, str]) -> str:
    return f"{N.MOTION}/{names[clip_name]}"


def anim_path(clip_name: str, names: dict[str, str]) -> str:
    """The SkelAnimation of a clip in the motion layer."""
    return f"{clip_prim_path(clip_name, names)}/{N.SKEL}/{N.ANIM}"


def _frame_range(library: MotionLibrary) -> tuple[float, float]:
    n = max((c.num_frames for c in library.clips.values()), default=1)
    return 0.0, float(max(n - 1, 0))


def build_motion_layer(library: MotionLibrary) -> Sdf.Layer:
    """One SkelRoot > Skeleton > SkelAnimation per clip under /Library/Motion, metres, Y up.

    Each clip's SkelRoot also holds a skinned ``Body`` (a reference to the
    shared body of its skeleton under the abstract /Library/Bodies) bound to
    the first palette material of /Library/Looks, and an ``extentsHint``, so
    the clips play as figures in usdview and Blender.
    """
    layer = Sdf.Layer.CreateAnonymous(".usdc")
    start, end = _frame_range(library)
    set_layer_metadata(layer, library.fps, default_prim=N.LIBRARY_PRIM, start=start, end=end,
                       doc="usdinteract library: source motion (UsdSkel)")
    names = dict(zip(library.clips, unique_names(list(library.clips)), strict=True))
    with Sdf.ChangeBlock():
        define_prim(layer, N.LIBRARY, "Scope")
        define_prim(layer, N.MOTION, "Scope")
        looks = author_palette(layer, LIBRARY_LOOKS, len(N.ACTOR_CHARACTERS))
        bodies = author_shared_bodies(layer, LIBRARY_BODIES, [c.skeleton for c in library.clips.values()])
        for cname, clip in library.clips.items():
            if abs(clip.fps - library.fps) > 1e-9:
                raise UsdInteractError(f"clip {cname!r} is at {clip.fps} fps, library at {library.fps}")
            root, _, _ = author_clip(layer, clip_prim_path(cname, names), clip)
            author_character_body(layer, root, clip.skeleton, clip.rotations, clip.translations, bodies, looks[0])
    return layer


def build_actions_layer(library: MotionLibrary) -> Sdf.Layer:
    """/Library/Actions (ActionGraph) with StandardPose and ActionUnit children."""
    layer = Sdf.Layer.CreateAnonymous(".usda")
    start, end = _frame_range(library)
    set_layer_metadata(layer, library.fps, default_prim=N.LIBRARY_PRIM, start=start, end=end,
                       doc="usdinteract library: action units and standard poses")
    clip_names = dict(zip(library.clips, unique_names(list(library.clips)), strict=True))
    pose_list = list(library.poses.values())
    prim_names = unique_names([p.name for p in pose_list] + [u.name for u in library.units])
    pose_paths = {p.name: f"{N.ACTIONS}/{n}" for p, n in zip(pose_list, prim_names, strict=False)}
    unit_paths = [f"{N.ACTIONS}/{n}" for n in prim_names[len(pose_list):]]
    with Sdf.ChangeBlock():
        define_prim(layer, N.LIBRARY, "Scope")
        graph = define_prim(layer, N.ACTIONS, S.ACTION_GRAPH)
        attr(graph, N.FRAMES_PER_SECOND, VT.Double, float(library.fps))
        attr(graph, N.LIBRARY_NAME, VT.String, library.name, custom=True, uniform=True)
        rel(graph, N.STANDARD_POSES, pose_paths.values())
        rel(graph, N.ACTION_UNITS, unit_paths)
        for pose in pose_list:
            spec = define_prim(layer, pose_paths[pose.name], S.STANDARD_POSE)
            attr(spec, N.NAME, VT.String, pose.name, custom=True, uniform=True)
            attr(spec, N.FEATURE, VT.FloatArray,
                 Vt.FloatArray.FromNumpy(np.asarray(pose.feature, dtype=np.float32).ravel()))
            attr(spec, N.MEMBERS, VT.StringArray, Vt.StringArray([f"{c}:{f}" for c, f in pose.members]))
        by_name = {u.name: p for u, p in zip(library.units, unit_paths, strict=True)}
        for unit, upath in zip(library.units, unit_paths, strict=True):
            if unit.clip not in library.clips:
                raise UsdInteractError(f"action unit {unit.name!r} uses unknown clip {unit.clip!r}")
            spec = _author_unit(layer, upath, unit, anim_path(unit.clip, clip_names), pose_paths)
            if unit.name in library.synthesized:
                attr(spec, N.SYNTHESIZED, VT.Bool, True, custom=True, uniform=True)
                rel(spec, N.SYNTHESIZED_FROM, [by_name[s] for s in library.synthesized[unit.name] if s in by_name],
                    custom=True)
    return layer


def _author_unit(layer: Sdf.Layer, path: str, u: ActionUnit, anim: str,
                 pose_paths: dict[str, str]) -> Sdf.PrimSpec:
    spec = define_prim(layer, path, S.ACTION_UNIT)
    attr(spec, N.NAME, VT.String, u.name, custom=True, uniform=True)
    attr(spec, N.LABEL, VT.Token, u.label)
    attr(spec, N.KIND, VT.Token, u.kind)
    attr(spec, N.CLIP, VT.String, u.clip)
    attr(spec, N.START_FRAME, VT.Int, int(u.start))
    attr(spec, N.END_FRAME, VT.Int, int(u.end))
    attr(spec, N.KEY_FRAME, VT.Int, -1 if u.key_frame is None else int(u.key_frame))
    if u.effector is not None:
        attr(spec, N.EFFECTOR, VT.Token, u.effector)
    if u.launch is not None:
        lp = u.launch
        attr(spec, N.REACH, VT.Float, float(lp.reach))
        attr(spec, N.DIRECTION, VT.Float, float(lp.direction))
        attr(spec, N.HEIGHT, VT.Float, float(lp.height))
        attr(spec, N.EFFECTOR_OFFSET, VT.Float3, tuple(float(x) for x in np.asarray(lp.effector_offset).ravel()[:3]))
        # Only where they differ from the unit's own fields, to stay lossless.
        if lp.effector != u.effector:
            attr(spec, N.LAUNCH_EFFECTOR, VT.String, lp.effector, custom=True, uniform=True)
        if lp.key_frame != u.key_frame:
            attr(spec, N.LAUNCH_KEY_FRAME, VT.Int, int(lp.key_frame), custom=True, uniform=True)
    rel(spec, N.ANIMATION, [anim])
    rel(spec, N.START_POSE, [pose_paths[u.start_pose]] if u.start_pose in pose_paths else [])
    rel(spec, N.END_POSE, [pose_paths[u.end_pose]] if u.end_pose in pose_paths else [])
    if u.start_pose and u.start_pose not in pose_paths:
        attr(spec, N.START_POSE_NAME, VT.String, u.start_pose, custom=True, uniform=True)
    if u.end_pose and u.end_pose not in pose_paths:
        attr(spec, N.END_POSE_NAME, VT.String, u.end_pose, custom=True, uniform=True)
    return spec


def _root_layer(root_path: Path, fps: float, kinds: list[str], start: float | None, end: float | None) -> Sdf.Layer:
    layer = Sdf.Layer.CreateAnonymous(".usda")
    set_layer_metadata(layer, fps, default_prim=N.LIBRARY_PRIM, start=start, end=end, root=True,
                       doc="usdinteract library stage")
    layer.subLayerPaths = [f"./{layer_path(root_path, k).name}" for k in LAYER_KINDS if k in kinds]
    spec = define_prim(layer, N.LIBRARY, "Scope")
    spec.SetInfo("kind", "assembly")
    return layer


def write_library(library: MotionLibrary, path: str | Path) -> Path:
    """Write the library stage (root + actions + motion layers) atomically; returns the root path.

    Existing patches/connectivity layers are dropped from the root: they
    describe units of the previous library.
    """
    root = Path(path)
    if root.suffix != ".usda":
        raise UsdInteractError("the library root layer must be a .usda file", where=root)
    root.parent.mkdir(parents=True, exist_ok=True)
    motion = build_motion_layer(library)
    actions = build_actions_layer(library)
    start, end = _frame_range(library)
    top = _root_layer(root, library.fps, ["actions", "motion"], start, end)
    targets = [root, layer_path(root, "actions"), layer_path(root, "motion")]
    with atomic_dir_outputs(targets) as tmp:
        save_layer_as(motion, tmp[targets[2]])
        save_layer_as(actions, tmp[targets[1]])
        save_layer_as(top, tmp[root])
    return root


def replace_sublayer(root_path: str | Path, kind: str, layer: Sdf.Layer, end_time: float | None = None) -> Path:
    """Write one stage layer (``kind`` in LAYER_KINDS) and list it in the root, atomically.

    The other layers stay untouched; the root keeps its metadata, but for
    ``endTimeCode`` when ``end_time`` is given (the patches layer makes the
    range cover its patches, so tools that play the stage's range play them
    whole). Returns the written layer's path.
    """
    root = Path(root_path)
    if not root.is_file():
        raise UsdInteractError("no such library stage", where=root)
    target = layer_path(root, kind)
    old = Sdf.Layer.OpenAsAnonymous(str(root))
    if old is None:
        raise SchemaError("cannot open the library root layer", where=root)
    fps = old.timeCodesPerSecond if old.HasTimeCodesPerSecond() else 30.0
    if not layer.HasTimeCodesPerSecond() or not layer.defaultPrim:
        set_layer_metadata(layer, fps, default_prim=layer.defaultPrim or N.LIBRARY_PRIM)
    present = {Path(p).name for p in old.subLayerPaths}
    kinds = [k for k in LAYER_KINDS if k == kind or layer_path(root, k).name in present]
    new_root = Sdf.Layer.CreateAnonymous(".usda")
    new_root.TransferContent(old)
    if end_time is not None:
        new_root.endTimeCode = float(end_time)
    new_root.subLayerPaths = [f"./{layer_path(root, k).name}" for k in kinds]
    with atomic_dir_outputs([target, root]) as tmp:
        save_layer_as(layer, tmp[target])
        save_layer_as(new_root, tmp[root])
    return target


# --- reading -------------------------------------------------------------
def _typed_prim(stage: Usd.Stage, path: str, type_name: str, where: str) -> Usd.Prim:
    prim = stage.GetPrimAtPath(path)
    if not prim:
        raise SchemaError(f"missing {type_name} prim", where=where, prim=path)
    if prim.GetTypeName() != type_name:
        raise SchemaError(f"prim is {prim.GetTypeName() or 'untyped'}, expected {type_name}", where=where,
                          prim=path)
    if not S.schema_registered() or not prim.GetPrimDefinition().GetPropertyNames():
        raise SchemaError(f"the usdinteract schema is not registered ({type_name} unknown)", where=where,
                          prim=path)
    return prim


def _targets(prim: Usd.Prim, name: str) -> list[str]:
    r = prim.GetRelationship(name)
    return [str(p) for p in r.GetTargets()] if r else []


def open_library_stage(path: str | Path) -> Usd.Stage:
    """Open a library stage, raising UsdInteractError naming the file when it cannot be read."""
    return open_stage(path)


def read_library(path: str | Path) -> MotionLibrary:
    """Read a library stage written by :func:`write_library` back into a MotionLibrary."""
    where = str(path)
    stage = open_library_stage(path)
    graph = _typed_prim(stage, N.ACTIONS, S.ACTION_GRAPH, where)
    fps = float(authored(graph, N.FRAMES_PER_SECOND, 30.0))

    poses: dict[str, StandardPose] = {}
    pose_by_path: dict[str, str] = {}
    for p in _targets(graph, N.STANDARD_POSES):
        prim = _typed_prim(stage, p, S.STANDARD_POSE, where)
        name = object_name(prim)
        members = []
        for m in authored(prim, N.MEMBERS, []) or []:
            clip, _, frame = str(m).rpartition(":")
            try:
                members.append((clip, int(frame)))
            except ValueError:
                raise SchemaError(f"bad member {m!r} (expected 'clip:frame')", where=where, prim=p) from None
        feature = authored(prim, N.FEATURE)
        poses[name] = StandardPose(name=name, feature=np.array(feature if feature is not None else [], float),
                                   members=members)
        pose_by_path[p] = name

    clips: dict[str, MotionClip] = {}
    motion = stage.GetPrimAtPath(N.MOTION)
    if motion:
        for child in motion.GetChildren():
            skel = child.GetChild(N.SKEL)
            anim = skel.GetChild(N.ANIM) if skel else None
            if not skel or not anim or not skel.IsA(UsdSkel.Skeleton) or not anim.IsA(UsdSkel.Animation):
                raise SchemaError("expected SkelRoot > Skeleton 'Skel' > SkelAnimation 'Anim'", where=where,
                                  prim=str(child.GetPath()))
            clip = read_own_clip(skel, anim, where)
            clips[clip.name] = clip

    units = []
    synthesized: dict[str, list[str]] = {}
    unit_names: dict[str, str] = {}
    for p in _targets(graph, N.ACTION_UNITS):
        u = _read_unit(stage, p, pose_by_path, where)
        if u.clip not in clips:
            raise SchemaError(f"unit uses clip {u.clip!r}, not in {N.MOTION}", where=where, prim=p)
        units.append(u)
        unit_names[p] = u.name
        prim = stage.GetPrimAtPath(p)
        if authored(prim, N.SYNTHESIZED, False):
            synthesized[u.name] = _targets(prim, N.SYNTHESIZED_FROM)
    # source units by name; a deleted source leaves its path
    synthesized = {k: [unit_names.get(t, t) for t in v] for k, v in synthesized.items()}
    return MotionLibrary(clips=clips, units=units, poses=poses, fps=fps,
                         name=str(authored(graph, N.LIBRARY_NAME, "Library")), synthesized=synthesized)


@dataclass(frozen=True)
class AuthoredUnit:
    """An ActionUnit prim's fields as authored, unchecked (None where unauthored; ``key_frame`` also for -1).

    What a tool that draws or indexes units needs from any stage holding them
    (a library, an exported patch, a hand-made stage) without reading and
    validating a whole library. ``animation`` is the first target of the
    ``animation`` rel.
    """

    path: str
    label: str | None
    kind: str | None
    clip: str | None
    start: int | None
    end: int | None
    key_frame: int | None
    animation: str | None


def unit_prims(stage: Usd.Stage) -> list[Usd.Prim]:
    """Every ActionUnit prim of the stage, in traversal order."""
    return [p for p in stage.Traverse() if p.GetTypeName() == S.ACTION_UNIT]


def read_authored_unit(prim: Usd.Prim) -> AuthoredUnit:
    """One ActionUnit prim's authored fields (see :class:`AuthoredUnit`)."""

    def opt(name: str, kind: type):
        v = authored(prim, name)
        return None if v is None else kind(v)

    key = opt(N.KEY_FRAME, int)
    r = prim.GetRelationship(N.ANIMATION)
    targets = r.GetTargets() if r else []
    return AuthoredUnit(path=str(prim.GetPath()), label=opt(N.LABEL, str), kind=opt(N.KIND, str),
                        clip=opt(N.CLIP, str), start=opt(N.START_FRAME, int), end=opt(N.END_FRAME, int),
                        key_frame=None if key is None or key < 0 else key,
                        animation=str(targets[0]) if targets else None)


def _read_unit(stage: Usd.Stage, path: str, pose_by_path: dict[str, str], where: str) -> ActionUnit:
    prim = _typed_prim(stage, path, S.ACTION_UNIT, where)
    label = authored(prim, N.LABEL)
    if not label:
        raise SchemaError("ActionUnit without a label", where=where, prim=path)
    key = int(authored(prim, N.KEY_FRAME, -1))
    effector = authored(prim, N.EFFECTOR)
    launch = None
    if authored(prim, N.REACH) is not None:
        launch = LaunchParams(
            effector=str(authored(prim, N.LAUNCH_EFFECTOR, effector or "")),
            key_frame=int(authored(prim, N.LAUNCH_KEY_FRAME, key)),
            reach=float(authored(prim, N.REACH)),
            direction=float(authored(prim, N.DIRECTION, 0.0)),
            height=float(authored(prim, N.HEIGHT, 0.0)),
            effector_offset=np.array(authored(prim, N.EFFECTOR_OFFSET, (0.0, 0.0, 0.0)), dtype=float),
        )

    def pose(rel_name: str, fallback_attr: str) -> str:
        t = _targets(prim, rel_name)
        if t:
            if t[0] not in pose_by_path:
                raise SchemaError(f"{rel_name} targets {t[0]}, not a StandardPose of the graph", where=where,
                                  prim=path)
            return pose_by_path[t[0]]
        return str(authored(prim, fallback_attr, ""))

    return ActionUnit(
        name=object_name(prim),
        label=str(label),
        clip=str(authored(prim, N.CLIP, "")),
        start=int(authored(prim, N.START_FRAME, 0)),
        end=int(authored(prim, N.END_FRAME, 0)),
        key_frame=None if key < 0 else key,
        effector=None if effector is None else str(effector),
        start_pose=pose(N.START_POSE, N.START_POSE_NAME),
        end_pose=pose(N.END_POSE, N.END_POSE_NAME),
        launch=launch,
    )
