"""The library's patches layers and standalone patch export.

``LIB_patches.usda`` (small, readable) holds ``/Library/Patches`` with one
``UsdInteractInteractionPatch`` per patch and its two to four
``UsdInteractPatchActor`` children (a third or fourth actor holds its own
r/theta1/theta2/delay relative to character 1); each actor also holds a playable character ``Character`` (SkelRoot)
whose ``Skel`` (Skeleton) is bound to the ``Anim`` (SkelAnimation) baked by
:func:`bake_patch`, with a skinned ``Body`` (a reference to the library's
shared body of that skeleton, /Library/Bodies) in the palette colour of its
character (/Library/Looks) and an ``extentsHint``, so the patches play as
figures in usdview and Blender. The heavy Skeleton/SkelAnimation specs live
in the binary ``LIB_patches_anim.usdc``, which the patches layer sublayers.
Rebuilding patches rewrites exactly these two files (and the root's sublayer
list).

In the library stage every patch sits in its own patch frame, so they would
all overlap at the origin: each patch's characters get a grid translate
(``GRID_SPACING``) on their SkelRoot, recorded as ``usdinteract:layoutOffset``
on the patch prim. :func:`export_patch` writes the patch without it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, Vt

from ..actions.library import MotionLibrary
from ..atomic import atomic_dir_outputs
from ..errors import SchemaError, UsdInteractError
from ..patches.bake import bake_patch
from ..patches.patch import InteractionPatch, PatchActor
from ..patches.patterns import MAX_CHARACTERS
from . import names as N
from . import schema as S
from .bodies import BODY, author_character_body, author_extents_hint, shared_body_paths
from .library_io import LIBRARY_BODIES, LIBRARY_LOOKS, open_library_stage, replace_sublayer
from .looks import LOOKS, author_palette, bind_material
from .skel_io import author_animation, author_skeleton
from .stage import (
    attr,
    authored,
    define_prim,
    object_name,
    rel,
    save_layer_as,
    set_layer_metadata,
    unique_names,
)

VT = Sdf.ValueTypeNames

GRID_SPACING = 4.0  # m between neighbouring patches in the library stage


def anim_layer_path(root_path: str | Path) -> Path:
    """``LIB.usda`` -> ``LIB_patches_anim.usdc``: the baked patch animation."""
    root = Path(root_path)
    return root.with_name(f"{root.stem}_patches_anim.usdc")


def grid_offsets(n: int, spacing: float = GRID_SPACING) -> np.ndarray:
    """(n, 3) translations laying ``n`` patches on a square grid on the ground."""
    cols = max(1, math.ceil(math.sqrt(n)))
    i = np.arange(n)
    return np.stack([(i % cols) * spacing, np.zeros(n), (i // cols) * spacing], axis=1).astype(float)


# --- authoring ----------------------------------------------------------------
def _prim_names(stage: Usd.Stage, type_name: str) -> dict[str, str]:
    """usdinteract:name -> prim path for every prim of ``type_name`` (units, poses) in the stage."""
    return {object_name(p): str(p.GetPath()) for p in stage.Traverse() if p.GetTypeName() == type_name}


def _skel_path(actor_path: str) -> str:
    """The Skeleton of a PatchActor's character; its SkelAnimation is ``<skel>/Anim``."""
    return f"{actor_path}/{N.CHARACTER}/{N.SKEL}"


def _author_patch(layer: Sdf.Layer, path: str, patch: InteractionPatch, unit_paths: dict[int, list[str]],
                  pose_paths: dict[str, str], offset: np.ndarray | None) -> None:
    """The InteractionPatch prim, its two PatchActors and their SkelRoots (not the skeleton specs)."""
    spec = define_prim(layer, path, S.INTERACTION_PATCH)
    attr(spec, N.PATTERN, VT.StringArray, Vt.StringArray([f"{c}:{lab}" for c, lab in patch.entries]))
    for name in (N.R, N.THETA1, N.THETA2, N.DELAY):  # named as the InteractionPatch fields
        attr(spec, name, VT.Float, float(getattr(patch, name)))
    attr(spec, N.START_CONFIG, VT.Float3, Gf.Vec3f(*(float(x) for x in patch.start_config)))
    attr(spec, N.END_CONFIG, VT.Float3, Gf.Vec3f(*(float(x) for x in patch.end_config)))
    attr(spec, N.DURATION, VT.Double, float(patch.duration))
    attr(spec, N.SCORE, VT.Float, float(patch.score))
    terms = list(patch.terms)
    attr(spec, N.SCORE_TERMS, VT.TokenArray, Vt.TokenArray(terms))
    attr(spec, N.SCORE_VALUES, VT.FloatArray, Vt.FloatArray([float(patch.terms[k]) for k in terms]))
    attr(spec, N.NAME, VT.String, patch.name, custom=True, uniform=True)
    attr(spec, N.PATTERN_NAME, VT.String, patch.pattern, custom=True, uniform=True)
    attr(spec, N.FPS, VT.Double, float(patch.fps), custom=True, uniform=True)
    if offset is not None:
        attr(spec, N.LAYOUT_OFFSET, VT.Double3, Gf.Vec3d(*(float(x) for x in offset)), custom=True, uniform=True)
    for actor in patch.actors:
        apath = f"{path}/{N.actor_name(actor.char)}"
        a = define_prim(layer, apath, S.PATCH_ACTOR)
        attr(a, N.CHARACTER_ID, VT.Int, int(actor.char))
        if actor.initial is not None:
            for name, value in zip((N.R, N.THETA1, N.THETA2, N.DELAY), actor.initial, strict=True):
                attr(a, name, VT.Float, float(value))
        # A relationship cannot list a target twice (a character may jab twice): the rel holds each
        # unit once, in first-use order, and unitOrder indexes it per played unit.
        distinct = list(dict.fromkeys(unit_paths[actor.char]))
        rel(a, N.ACTOR_UNITS, distinct)
        attr(a, N.UNIT_ORDER, VT.IntArray, Vt.IntArray([distinct.index(u) for u in unit_paths[actor.char]]),
             custom=True, uniform=True)
        attr(a, N.UNIT_START_TIMES, VT.DoubleArray, Vt.DoubleArray([float(t) for t in actor.start_times]))
        for rel_name, pose, fallback in ((N.START_POSE, actor.start_pose, N.START_POSE_NAME),
                                         (N.END_POSE, actor.end_pose, N.END_POSE_NAME)):
            rel(a, rel_name, [pose_paths[pose]] if pose in pose_paths else [])
            if pose and pose not in pose_paths:
                attr(a, fallback, VT.String, pose, custom=True, uniform=True)
        root = define_prim(layer, f"{apath}/{N.CHARACTER}", "SkelRoot")
        if offset is not None:
            attr(root, "xformOp:translate", VT.Double3, Gf.Vec3d(*(float(x) for x in offset)))
            attr(root, "xformOpOrder", VT.TokenArray, Vt.TokenArray(["xformOp:translate"]), uniform=True)


def _author_character(layer: Sdf.Layer, actor_path: str, clip, bodies: dict[bytes, str], material: str) -> None:
    """Skeleton ``Skel`` bound to SkelAnimation ``Anim`` and the skinned ``Body`` under the actor's ``Character``
    SkelRoot (and its extentsHint)."""
    skel = _skel_path(actor_path)
    author_skeleton(layer, skel, clip.skeleton, anim_path=f"{skel}/{N.ANIM}")
    author_animation(layer, f"{skel}/{N.ANIM}", clip)
    author_character_body(layer, f"{actor_path}/{N.CHARACTER}", clip.skeleton, clip.rotations, clip.translations,
                          bodies, material)


def actor_colours(patches: Sequence[InteractionPatch]) -> int:
    """Palette colours the actors need: one per character of the largest patch (two at least)."""
    return max([len(N.ACTOR_CHARACTERS), *(p.characters for p in patches)])


def build_patch_layers(library: MotionLibrary, patches: Sequence[InteractionPatch],
                       unit_paths: dict[str, str], pose_paths: dict[str, str],
                       anim_name: str, bodies: dict[bytes, str] | None = None) -> tuple[Sdf.Layer, Sdf.Layer]:
    """(patches .usda layer, baked animation .usdc layer) for ``patches`` laid out on a grid.

    ``bodies`` (body key -> prim path) are the library's shared bodies the
    actors reference; an actor whose skeleton has none gets its own copy.
    """
    names = [p.name for p in patches]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise UsdInteractError(f"duplicate patch names: {', '.join(dup)}")
    prim_names = unique_names(names)
    offsets = grid_offsets(len(patches))
    fps = float(library.fps)
    end = max((round(p.duration * fps) for p in patches), default=0)
    top = Sdf.Layer.CreateAnonymous(".usda")
    anim = Sdf.Layer.CreateAnonymous(".usdc")
    set_layer_metadata(top, fps, default_prim=N.LIBRARY_PRIM, doc="usdinteract library: interaction patches")
    set_layer_metadata(anim, fps, default_prim=N.LIBRARY_PRIM, start=0.0, end=float(end),
                       doc="usdinteract library: baked interaction patch animation (UsdSkel)")
    top.subLayerPaths = [f"./{anim_name}"]
    baked = [bake_patch(library, p) for p in patches]
    with Sdf.ChangeBlock():
        define_prim(top, N.LIBRARY, "Scope")
        define_prim(top, N.PATCHES, "Scope")
        # the same materials as the motion layer's, so the layer stands on its own
        looks = author_palette(anim, LIBRARY_LOOKS, actor_colours(patches))
        for patch, pname, off, clips in zip(patches, prim_names, offsets, baked, strict=True):
            path = f"{N.PATCHES}/{pname}"
            try:
                upaths = {a.char: [unit_paths[u] for u in a.units] for a in patch.actors}
            except KeyError as err:
                raise UsdInteractError(f"patch {patch.name!r} uses unit {err.args[0]!r}, not in the library") \
                    from None
            _author_patch(top, path, patch, upaths, pose_paths, off)
            for actor, clip in zip(patch.actors, clips, strict=True):
                _author_character(anim, f"{path}/{N.actor_name(actor.char)}", clip, bodies or {},
                                  looks[actor.char - 1])
    return top, anim


def write_patches(root_path: str | Path, library: MotionLibrary, patches: Sequence[InteractionPatch]) -> Path:
    """Write the library's patches layer and its baked animation layer atomically; returns the patches layer.

    The motion and actions layers are not touched; the root only gains (or
    keeps) the patches sublayer.
    """
    root = Path(root_path)
    stage = open_library_stage(root)
    unit_paths = _prim_names(stage, S.ACTION_UNIT)
    pose_paths = _prim_names(stage, S.STANDARD_POSE)
    # the shared bodies the motion layer holds (none in a library written before bodies were)
    shared = shared_body_paths(LIBRARY_BODIES, [c.skeleton for c in library.clips.values()])
    bodies = {k: path for k, (path, _) in shared.items() if stage.GetPrimAtPath(path)}
    del stage
    anim_target = anim_layer_path(root)
    top, anim = build_patch_layers(library, patches, unit_paths, pose_paths, anim_target.name, bodies)
    # The anim file is renamed into place only after the patches layer and root are.
    clip_end = max((c.num_frames - 1 for c in library.clips.values()), default=0)
    with atomic_dir_outputs([anim_target]) as tmp:
        save_layer_as(anim, tmp[anim_target])
        target = replace_sublayer(root, "patches", top, end_time=max(clip_end, anim.endTimeCode))
    return target


# --- reading --------------------------------------------------------------------
def _get(prim: Usd.Prim, name: str, where: str, required: bool = True, default=None):
    a = prim.GetAttribute(name)
    if not a or not a.HasAuthoredValue():
        if required:
            raise SchemaError(f"missing attribute {name!r}", where=where, prim=str(prim.GetPath()))
        return default
    return a.Get()


def _target_names(stage: Usd.Stage, prim: Usd.Prim, rel_name: str, type_name: str, where: str) -> list[str]:
    r = prim.GetRelationship(rel_name)
    out = []
    for t in (r.GetTargets() if r else []):
        p = stage.GetPrimAtPath(t)
        if not p or p.GetTypeName() != type_name:
            raise SchemaError(f"{rel_name} targets {t}, not a {type_name}", where=where, prim=str(prim.GetPath()))
        out.append(object_name(p))
    return out


def _read_actor(stage: Usd.Stage, prim: Usd.Prim, where: str) -> PatchActor:
    path = str(prim.GetPath())
    if prim.GetTypeName() != S.PATCH_ACTOR:
        raise SchemaError(f"expected a {S.PATCH_ACTOR}, found {prim.GetTypeName() or 'untyped'}", where=where,
                          prim=path)
    char = int(_get(prim, N.CHARACTER_ID, where))
    targets = _target_names(stage, prim, N.ACTOR_UNITS, S.ACTION_UNIT, where)
    times = [float(t) for t in _get(prim, N.UNIT_START_TIMES, where)]
    order = [int(i) for i in _get(prim, N.UNIT_ORDER, where, required=False, default=range(len(targets)))]
    if len(times) != len(order) or not order or min(order) < 0 or max(order) >= len(targets):
        raise SchemaError(f"{len(targets)} units, {len(order)} unit indices and {len(times)} unitStartTimes "
                          "do not match", where=where, prim=path)
    units = [targets[i] for i in order]

    def pose(rel_name: str, fallback: str) -> str:
        names = _target_names(stage, prim, rel_name, S.STANDARD_POSE, where)
        return names[0] if names else str(_get(prim, fallback, where, required=False, default=""))

    initial = None
    if char > 2:
        initial = tuple(float(_get(prim, name, where)) for name in (N.R, N.THETA1, N.THETA2, N.DELAY))
    return PatchActor(char=char, units=units, start_times=times, start_pose=pose(N.START_POSE, N.START_POSE_NAME),
                      end_pose=pose(N.END_POSE, N.END_POSE_NAME), initial=initial)


def actor_prims(prim: Usd.Prim, where: str) -> list[Usd.Prim]:
    """The PatchActor children Actor1..ActorN of an InteractionPatch prim (N from 2 to MAX_CHARACTERS)."""
    out = []
    for c in range(1, MAX_CHARACTERS + 1):
        child = prim.GetChild(N.actor_name(c))
        if not child:
            if c in N.ACTOR_CHARACTERS:
                raise SchemaError(f"missing PatchActor '{N.actor_name(c)}'", where=where, prim=str(prim.GetPath()))
            break
        out.append(child)
    return out


def read_patch_prim(stage: Usd.Stage, prim: Usd.Prim, where: str) -> InteractionPatch:
    """One InteractionPatch prim (library or exported stage) as an InteractionPatch."""
    path = str(prim.GetPath())
    entries = []
    for e in _get(prim, N.PATTERN, where):
        c, _, label = str(e).partition(":")
        if not c.strip().isdigit() or not label:
            raise SchemaError(f"bad pattern entry {e!r} (expected 'char:label')", where=where, prim=path)
        entries.append((int(c), label))
    actors = [_read_actor(stage, child, where) for child in actor_prims(prim, where)]
    terms = [str(t) for t in _get(prim, N.SCORE_TERMS, where)]
    values = [float(v) for v in _get(prim, N.SCORE_VALUES, where)]
    if len(terms) != len(values):
        raise SchemaError("scoreTerms and scoreValues differ in length", where=where, prim=path)
    return InteractionPatch(
        name=object_name(prim),
        pattern=str(_get(prim, N.PATTERN_NAME, where)),
        entries=entries,
        actors=tuple(actors),
        r=float(_get(prim, N.R, where)),
        theta1=float(_get(prim, N.THETA1, where)),
        theta2=float(_get(prim, N.THETA2, where)),
        delay=float(_get(prim, N.DELAY, where)),
        start_config=np.array(_get(prim, N.START_CONFIG, where), dtype=np.float64),
        end_config=np.array(_get(prim, N.END_CONFIG, where), dtype=np.float64),
        duration=float(_get(prim, N.DURATION, where)),
        score=float(_get(prim, N.SCORE, where)),
        terms=dict(zip(terms, values, strict=True)),
        fps=float(_get(prim, N.FPS, where, required=False, default=stage.GetTimeCodesPerSecond())),
    )


def patch_prims(stage: Usd.Stage) -> list[Usd.Prim]:
    """Every InteractionPatch prim of the stage, in traversal order."""
    return [p for p in stage.Traverse() if p.GetTypeName() == S.INTERACTION_PATCH]


def read_patches(root_path: str | Path) -> list[InteractionPatch]:
    """Every InteractionPatch of a library (or exported patch) stage, in stage order."""
    where = str(root_path)
    stage = open_library_stage(root_path)
    return [read_patch_prim(stage, p, where) for p in patch_prims(stage)]


def played_units(actor: Usd.Prim) -> list[tuple[Sdf.Path, float]] | None:
    """(ActionUnit prim path, start time s) of each unit a PatchActor plays, in play order, as authored.

    The ``units`` rel holds each unit once; ``usdinteract:unitOrder`` indexes
    it per played unit (unauthored: the rel's order), parallel to
    ``unitStartTimes``. None when they do not match. The targets' types are
    not checked.
    """
    r = actor.GetRelationship(N.ACTOR_UNITS)
    distinct = r.GetTargets() if r else []
    order = [int(i) for i in authored(actor, N.UNIT_ORDER, range(len(distinct)))]
    times = [float(t) for t in authored(actor, N.UNIT_START_TIMES, [])]
    if len(order) != len(times) or any(not 0 <= i < len(distinct) for i in order):
        return None
    return [(distinct[i], t) for i, t in zip(order, times, strict=True)]


@dataclass(frozen=True)
class PatchOutline:
    """An InteractionPatch prim read leniently: name, rate, length (s), and per PatchActor child (in prim order)
    its path and :func:`played_units` (None: they do not match)."""

    path: str
    name: str
    fps: float
    duration: float
    actors: list[tuple[str, list[tuple[Sdf.Path, float]] | None]]


def read_patch_outline(stage: Usd.Stage, prim: Usd.Prim) -> PatchOutline:
    """What a tool drawing a patch needs, without the checks of :func:`read_patch_prim`; unauthored ``fps`` is
    the stage's rate, unauthored ``duration`` 0."""
    actors = [(str(a.GetPath()), played_units(a)) for a in prim.GetChildren() if a.GetTypeName() == S.PATCH_ACTOR]
    return PatchOutline(path=str(prim.GetPath()), name=object_name(prim),
                        fps=float(authored(prim, N.FPS, stage.GetTimeCodesPerSecond())),
                        duration=float(authored(prim, N.DURATION, 0.0)), actors=actors)


# --- export -----------------------------------------------------------------------
def _copy_unit(src: Usd.Prim, layer: Sdf.Layer, path: str, start: int, anim: str, clip_name: str,
               pose_paths: dict[str, str], pose_names: tuple[str, str]) -> None:
    """A copy of a library ActionUnit re-expressed on the patch's baked animation (patch frames)."""
    spec = define_prim(layer, path, S.ACTION_UNIT)
    s0, s1 = int(src.GetAttribute(N.START_FRAME).Get()), int(src.GetAttribute(N.END_FRAME).Get())
    key = src.GetAttribute(N.KEY_FRAME).Get()
    for a in src.GetAuthoredAttributes():
        name = a.GetName()
        if name in (N.START_FRAME, N.END_FRAME, N.KEY_FRAME, N.CLIP):
            continue
        attr(spec, name, a.GetTypeName(), a.Get(), custom=a.IsCustom(),
             uniform=a.GetVariability() == Sdf.VariabilityUniform)
    attr(spec, N.CLIP, VT.String, clip_name)
    attr(spec, N.START_FRAME, VT.Int, start)
    attr(spec, N.END_FRAME, VT.Int, start + s1 - s0)
    attr(spec, N.KEY_FRAME, VT.Int, -1 if key is None or key < 0 else start + int(key) - s0)
    attr(spec, N.SOURCE_UNIT, VT.String, str(src.GetPath()), custom=True, uniform=True)
    attr(spec, N.SOURCE_CLIP, VT.String, str(src.GetAttribute(N.CLIP).Get()), custom=True, uniform=True)
    attr(spec, N.SOURCE_START_FRAME, VT.Int, s0, custom=True, uniform=True)
    rel(spec, N.ANIMATION, [anim])
    for rel_name, pose in zip((N.START_POSE, N.END_POSE), pose_names, strict=True):
        rel(spec, rel_name, [pose_paths[pose]] if pose in pose_paths else [])


def export_patch(root_path: str | Path, name: str, out_path: str | Path) -> Path:
    """A standalone stage of patch ``name`` (all its characters), in the patch frame at the origin.

    Holds the InteractionPatch with its PatchActors, every character (SkelRoot >
    Skeleton bound to the baked SkelAnimation), and copies of the used action
    units re-expressed in patch frames on each character's animation (and
    their standard poses), so it is self-contained and passes ``check``.
    """
    root = Path(root_path)
    out = Path(out_path)
    where = str(root)
    if out.suffix not in (".usda", ".usdc", ".usd"):
        raise UsdInteractError("the exported patch must be a .usda/.usdc/.usd file", where=out)
    stage = open_library_stage(root)
    found = {object_name(p): p for p in patch_prims(stage)}
    if name not in found:
        avail = ", ".join(sorted(found)) or "none (run 'usdinteract patches build')"
        raise UsdInteractError(f"no patch named {name!r}; available: {avail}", where=where)
    src = found[name]
    patch = read_patch_prim(stage, src, where)
    fps = float(patch.fps)
    total = int(round(patch.duration * fps)) + 1
    pname = unique_names([name])[0]
    ppath = f"/{pname}"

    layer = Sdf.Layer.CreateAnonymous(out.suffix)
    set_layer_metadata(layer, fps, default_prim=pname, start=0.0, end=float(total - 1), root=True,
                       doc=f"usdinteract interaction patch {name!r} (pattern {patch.pattern})")
    pose_prims: dict[str, Usd.Prim] = {}
    actor_units: dict[int, list[tuple[Usd.Prim, int]]] = {}
    for actor in patch.actors:
        # read_patch_prim checked the actor: its played units match its start times
        played = played_units(src.GetChild(N.actor_name(actor.char)))
        actor_units[actor.char] = [(stage.GetPrimAtPath(t), int(round(st * fps))) for t, st in played]
        for u, _ in actor_units[actor.char]:
            for r in (N.START_POSE, N.END_POSE):
                for t in u.GetRelationship(r).GetTargets():
                    pp = stage.GetPrimAtPath(t)
                    pose_prims[_pose_prim_name(pp)] = pp
    pose_names = sorted(pose_prims)
    poses_scope = f"{ppath}/{N.POSES_SCOPE}"
    looks_scope = f"{ppath}/{LOOKS}"
    pose_paths = {n: f"{poses_scope}/{pn}" for n, pn in zip(pose_names, unique_names(pose_names), strict=True)}

    with Sdf.ChangeBlock():
        unit_paths: dict[int, list[str]] = {}
        for actor in patch.actors:
            names = unique_names([u.GetName() for u, _ in actor_units[actor.char]])
            unit_paths[actor.char] = [f"{ppath}/{N.actor_name(actor.char)}/{N.UNITS_SCOPE}/{n}" for n in names]
        _author_patch(layer, ppath, patch, unit_paths, pose_paths, offset=None)
        looks = author_palette(layer, looks_scope, actor_colours([patch]))
        define_prim(layer, poses_scope, "Scope")
        for n in pose_names:
            sp = pose_prims[n]
            spec = define_prim(layer, pose_paths[n], S.STANDARD_POSE)
            for a in sp.GetAuthoredAttributes():
                attr(spec, a.GetName(), a.GetTypeName(), a.Get(), custom=a.IsCustom(),
                     uniform=a.GetVariability() == Sdf.VariabilityUniform)
        for actor in patch.actors:
            apath = f"{ppath}/{N.actor_name(actor.char)}"
            skel_src = src.GetChild(N.actor_name(actor.char)).GetChild(N.CHARACTER).GetChild(N.SKEL)
            if not skel_src or not skel_src.GetChild(N.ANIM):
                raise SchemaError(f"actor has no baked {N.CHARACTER}/{N.SKEL}/{N.ANIM}", where=where,
                                  prim=str(src.GetPath()) + f"/{N.actor_name(actor.char)}")
            skel, anim = _skel_path(apath), f"{_skel_path(apath)}/{N.ANIM}"
            _copy_prim(skel_src, layer, skel)
            rel(layer.GetPrimAtPath(skel), "skel:animationSource", [anim])
            char_src = skel_src.GetParent()
            body_src = char_src.GetChild(BODY)
            if body_src:  # libraries written before bodies were have none
                body = f"{apath}/{N.CHARACTER}/{BODY}"
                _copy_prim(body_src, layer, body)
                rel(layer.GetPrimAtPath(body), "skel:skeleton", [skel])
                bind_material(layer.GetPrimAtPath(body), looks[actor.char - 1])
            hint = char_src.GetAttribute("extentsHint")
            if hint and hint.HasAuthoredValue():
                author_extents_hint(layer.GetPrimAtPath(f"{apath}/{N.CHARACTER}"), np.array(hint.Get()))
            anim_spec = layer.GetPrimAtPath(anim)
            clip_name = str(anim_spec.attributes[N.CLIP_NAME].default) if N.CLIP_NAME in anim_spec.attributes \
                else f"{name}_actor{actor.char}"
            define_prim(layer, f"{apath}/{N.UNITS_SCOPE}", "Scope")
            for (u, start), upath in zip(actor_units[actor.char], unit_paths[actor.char], strict=True):
                poses = (_pose_name(stage, u, N.START_POSE), _pose_name(stage, u, N.END_POSE))
                _copy_unit(u, layer, upath, start, anim, clip_name, pose_paths, poses)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_dir_outputs([out]) as tmp:
        save_layer_as(layer, tmp[out])
    return out


def _pose_name(stage: Usd.Stage, unit: Usd.Prim, rel_name: str) -> str:
    t = unit.GetRelationship(rel_name).GetTargets()
    if not t:
        return ""
    return _pose_prim_name(stage.GetPrimAtPath(t[0]))


def _pose_prim_name(pose: Usd.Prim) -> str:
    # unlike object_name, an authored empty name also falls back to the prim name
    return str(pose.GetAttribute(N.NAME).Get() or pose.GetName())


def _copy_prim(src: Usd.Prim, layer: Sdf.Layer, path: str) -> None:
    """Copy a composed prim subtree (attributes with defaults and time samples, relationships) as specs."""
    spec = define_prim(layer, path, src.GetTypeName())
    schemas = src.GetAppliedSchemas()
    if schemas:
        spec.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=list(schemas)))
    for a in src.GetAuthoredAttributes():
        a_spec = attr(spec, a.GetName(), a.GetTypeName(), None, custom=a.IsCustom(),
                      uniform=a.GetVariability() == Sdf.VariabilityUniform)
        for key in ("interpolation", "elementSize"):  # primvar metadata: how the values map to the points
            if a.HasAuthoredMetadata(key):
                a_spec.SetInfo(key, a.GetMetadata(key))
        times = a.GetTimeSamples()
        if times:
            for t in times:
                layer.SetTimeSample(a_spec.path, t, a.Get(t))
        elif a.HasAuthoredValue():
            a_spec.default = a.Get()
    for r in src.GetAuthoredRelationships():
        rel(spec, r.GetName(), r.GetTargets(), custom=r.IsCustom())
    for child in src.GetChildren():
        _copy_prim(child, layer, f"{path}/{child.GetName()}")
