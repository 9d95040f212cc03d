"""Retargeted scenes: a composed scene's characters rebound to studio character assets, in new layers.

``NEW/SCENE.usda`` (defaultPrim /Scene) sublayers, strongest first:

- the original scene's events layer, by relative path: events keep their
  rels to the same character paths and the library.
- ``SCENE_layout.usda``: /Scene/Characters/<key>, a SkelRoot (kind
  ``component``) *referencing* the character asset's SkelRoot (relative asset
  path, never a copy), with the asset's units and up axis taken to the
  scene's (metres, Y up) by its ``xformOp:transform``, ``extentsHint`` over
  the whole motion, the original's visibility, and a ``look`` variantSet:
  ``asset`` (the asset's own materials) and one variant per preview palette
  colour (``Color_00`` ...), each binding a /Scene/Looks UsdPreviewSurface to
  every skinned mesh of the asset; each character starts on its own colour.
  ``usdinteract:asset`` / ``usdinteract:height`` record the choice,
  ``usdinteract:bodySize`` the body against the library skeleton's (the
  size the composer gave its torso capsule).
- ``SCENE_anim.usdc``: /Scene/Animations/<key>, one SkelAnimation per
  character on the asset's joint order, with the writer's segment records.
  By default (a scene written with value clips) it holds no samples: it
  sequences its asset's shared clip in ``SCENE_units.usdc`` (/Units/Asset_<k>,
  each units timeline retargeted once per asset, :mod:`usdinteract.retarget.playback`;
  ``SCENE_units_manifest.usda``) by ``clipTimes``, and the character's
  SkelRoot carries its placement (translate + rotateY held per piece, as the
  scene writer's), its size (a uniform ``xformOp:scale``: the stride it was
  composed with) and the asset's axes and units (``xformOp:transform``).
  Baked instead (one sample per frame, in the asset's own skeleton space and
  units; a character's height the root joints' scale) for a baked source
  scene and for ``retarget --height-range`` (heights that differ from the
  strides the scene was composed with would need a clip each).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

from ..atomic import atomic_dir_outputs
from ..compose.playback_data import PlaybackPiece, PlaybackPlan
from ..compose.scene import Scene
from ..errors import UsdInteractError
from ..motion.fk import forward_kinematics
from ..palette import PALETTE_SRGB
from ..retarget.playback import CharacterClip, RetargetedPlayback
from ..retarget.scene import SourceCharacter
from . import names as N
from . import schema as S
from .bodies import author_extents_hint
from .character_assets import CharacterAsset, asset_matrices
from .looks import LOOKS, apply_api, author_palette, bind_material, material_name
from .scene_io import scene_layer_path
from .scene_layers import author_placement
from .skel_io import _from_matrices, _skeleton_from_prim
from .stage import (
    attr,
    authored,
    define_prim,
    object_name,
    open_stage,
    rel,
    relative_asset_path,
    save_layer_as,
    set_layer_metadata,
)

VT = Sdf.ValueTypeNames
LOOK_SET = "look"
ASSET_LOOK = "asset"  # the look variant that keeps the asset's own materials
ASSET_ATTR = N.NS + "asset"
HEIGHT_ATTR = N.NS + "height"
BODY_SIZE_ATTR = N.NS + "bodySize"  # standing height over the library skeleton's: its torso capsule's radius factor
_PAD = 0.01


@dataclass
class SceneSources:
    """What a retarget needs of a composed scene: its frames, characters (played motion on the library
    skeleton, visibility, segment records), events, attack units, and the layers it keeps."""

    path: Path
    fps: float
    frames: int
    characters: list[SourceCharacter]
    visibility: dict[str, list[tuple[float, str]]]
    segment_ends: dict[str, list[int]]
    events: list[tuple[str, tuple[str, ...], int, int]]
    attack_units: dict[str, tuple[int, str]]
    events_layer: Path | None
    seed: int | None = None
    arena: tuple[float, float] | None = None


@dataclass
class RetargetWriteReport:
    """What :func:`write_retargeted_scene` wrote."""

    root: Path
    layers: dict[str, Path]
    characters: int
    frames: int
    assets: list[str]
    per_asset: dict[str, int]
    heights: tuple[float, float]
    seconds: float
    reuse: bool = False
    layer_bytes: dict[str, int] = field(default_factory=dict)


def _attack_units(stage: Usd.Stage, roles_of: dict[str, str]) -> dict[str, tuple[int, str]]:
    """unit name -> (key frame from its first frame, effector role) of the library's attack units."""
    lib = stage.GetPrimAtPath(N.LIBRARY_REF)
    out: dict[str, tuple[int, str]] = {}
    if not lib:
        return out
    for prim in Usd.PrimRange(lib, Usd.PrimAllPrimsPredicate):
        if prim.GetTypeName() != S.ACTION_UNIT:
            continue
        key, start, eff = (authored(prim, n) for n in (N.KEY_FRAME, N.START_FRAME, N.EFFECTOR))
        if key is None or key < 0 or start is None or not eff or str(eff) not in roles_of:
            continue
        out[object_name(prim)] = (int(key) - int(start), roles_of[str(eff)])
    return out


def _scene_stage(path: str | Path) -> tuple[str, Usd.Stage, Usd.Prim]:
    """(the file as errors name it, the scene's stage, its characters' prim); a one-line error for a stage that
    is not a scene."""
    where = str(path)
    stage = open_stage(path)
    chars_root = stage.GetPrimAtPath(N.CHARACTERS)
    if not chars_root:
        raise UsdInteractError(f"not a scene stage (no {N.CHARACTERS})", where=where)
    return where, stage, chars_root


def _animated_characters(stage: Usd.Stage, chars_root: Usd.Prim, where: str):
    """(SkelRoot, Skeleton prim, its query, the Skeleton read in metres) of each scene character, in the stage's
    order; a one-line error naming the prim for a character without an animated Skeleton."""
    cache = UsdSkel.Cache()
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    for prim in chars_root.GetChildren():
        if not prim.IsA(UsdSkel.Root):
            continue
        cache.Populate(UsdSkel.Root(prim), Usd.PrimDefaultPredicate)
        skel = next((p for p in Usd.PrimRange(prim) if p.IsA(UsdSkel.Skeleton)), None)
        q = cache.GetSkelQuery(UsdSkel.Skeleton(skel)) if skel else None
        if not q or not q.GetAnimQuery():
            raise UsdInteractError("character has no animated Skeleton", where=where, prim=str(prim.GetPath()))
        parents = np.asarray(q.GetTopology().GetParentIndices(), dtype=np.int64)
        rq, rt, _ = _from_matrices(np.array(q.ComputeJointLocalTransforms(Usd.TimeCode.Default(), True)))
        exact = authored(skel, N.REST_ROTATIONS)
        if exact is not None and len(exact) == len(parents):
            rq = np.array(exact, dtype=np.float64)
        yield prim, skel, q, _skeleton_from_prim(skel, parents, rq, rt * mpu, mpu)


def read_scene_sources(path: str | Path) -> SceneSources:
    """Every character of a composed scene stage as played (through UsdSkel: value clips, placement), with
    one-line errors naming the file and prim."""
    where, stage, chars_root = _scene_stage(path)
    t0, t1 = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    times = [Usd.TimeCode(float(t)) for t in np.arange(t0, t1 + 0.5)]
    xf = UsdGeom.XformCache()
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    chars: list[SourceCharacter] = []
    vis: dict[str, list[tuple[float, str]]] = {}
    ends: dict[str, list[int]] = {}
    roles_of: dict[str, str] = {}
    for prim, skel, q, sk in _animated_characters(stage, chars_root, where):
        parents = sk.parents
        local = np.array([np.asarray(q.ComputeJointLocalTransforms(t)) for t in times])
        place = np.empty((len(times), 4, 4))
        for i, t in enumerate(times):
            xf.SetTime(t)
            place[i] = np.asarray(xf.GetLocalToWorldTransform(skel))
        roots = np.nonzero(parents < 0)[0]
        local[:, roots] = local[:, roots] @ place[:, None]
        rot, tr, _ = _from_matrices(local)
        # a character of another size (compose.scene.SceneCharacter.stride) is scaled as a whole by its root's
        # transform: its joints' offsets below the roots grow with it
        size = float(np.median(np.linalg.norm(place[:, 0, :3], axis=-1)))
        if abs(size - 1.0) > 1e-9:
            below = parents >= 0
            tr[:, below] *= size
        tr *= mpu
        name = str(authored(prim, N.CHARACTER_NAME, prim.GetName()))
        anim = stage.GetPrimAtPath(q.GetAnimQuery().GetPrim().GetPath())
        units = [str(u) for u in authored(anim, N.SEGMENT_UNITS, [])]
        starts = [int(s) for s in authored(anim, N.SEGMENT_STARTS, [])]
        seg_ends = [int(s) for s in authored(anim, N.SEGMENT_ENDS, [])]
        patches = [str(p) for p in authored(anim, N.SEGMENT_PATCHES, [])]
        if not (len(units) == len(starts) == len(seg_ends) == len(patches)):
            units, starts, seg_ends, patches = [], [], [], []
        # the scene records where each segment starts, not from which unit frame: a segment cut at frame 0
        # may have started earlier, so only later ones say where their key frames fall
        segs = [(s, 0 if s > 0 else 10**9, e, p) for s, e, p in zip(starts, seg_ends, patches, strict=True)]
        chars.append(SourceCharacter(prim.GetName(), name, sk, rot, tr, units, segs,
                                     size if abs(size - 1.0) > 1e-9 else 1.0))
        v = prim.GetAttribute("visibility")
        vis[prim.GetName()] = [(float(t), str(v.Get(t))) for t in v.GetTimeSamples()] if v else []
        ends[prim.GetName()] = seg_ends
        roles_of.update({sk.joint_names[j]: r for r, j in sk.roles.items()})
    if not chars:
        raise UsdInteractError("the scene has no characters", where=where, prim=N.CHARACTERS)
    events, ev_layer, seed, arena = _scene_extras(stage, path, {c.key: c.name for c in chars})
    return SceneSources(Path(path), stage.GetTimeCodesPerSecond(), len(times), chars, vis, ends, events,
                        _attack_units(stage, roles_of), ev_layer, seed, arena)


def _scene_extras(stage: Usd.Stage, path: str | Path, name_of: dict[str, str]):
    """A scene stage's events (patch, character names, start, end), events layer (None if absent), seed and
    arena."""
    t0 = stage.GetStartTimeCode()
    events = []
    ev_root = stage.GetPrimAtPath(N.EVENTS)
    for e in (ev_root.GetChildren() if ev_root else []):
        who = tuple(name_of.get(t.name, t.name) for t in e.GetRelationship(N.EVENT_CHARACTERS).GetTargets())
        p, a, b = authored(e, N.PATCH_NAME), authored(e, N.START_TIME), authored(e, N.END_TIME)
        if p is not None and a is not None and b is not None:
            events.append((str(p), who, int(round(a - t0)), int(round(b - t0))))
    ev_layer = scene_layer_path(path, "events")
    top = stage.GetPrimAtPath(N.SCENE)
    seed = authored(top, N.SCENE_SEED)
    arena = authored(top, N.SCENE_ARENA)
    return (events, ev_layer if ev_layer.is_file() else None, None if seed is None else int(seed),
            None if arena is None else (float(arena[0]), float(arena[1])))


@dataclass
class ScenePlayback:
    """A composed scene's playback read back from its value clips (:func:`read_scene_playback`): the plan (units
    timelines from the clip assets, every character's pieces, placement and size), each character's segment
    records (start, first unit frame, until, patch), and the scene's visibility by prim key."""

    plan: PlaybackPlan
    records: dict[str, list[tuple[int, int, int, str]]]
    visibility: dict[str, list[tuple[float, str]]]
    fps: float
    events: list[tuple[str, tuple[str, ...], int, int]]
    attack_units: dict[str, tuple[int, str]]
    events_layer: Path | None
    seed: int | None
    arena: tuple[float, float] | None


def _clip_arrays(layer: Sdf.Layer, prim: str) -> tuple[np.ndarray, np.ndarray, list[tuple[str, int, int]]]:
    """A clip prim's rotations (L, J, 4) / translations (L, J, 3) over its frames and its runs' records."""
    spec = layer.GetPrimAtPath(prim)
    r_path, t_path = spec.path.AppendProperty("rotations"), spec.path.AppendProperty("translations")
    times = sorted(layer.ListTimeSamplesForPath(r_path))
    rot = np.array([np.asarray(layer.QueryTimeSample(r_path, t)) for t in times], dtype=np.float64)
    tr = np.array([np.asarray(layer.QueryTimeSample(t_path, t)) for t in times], dtype=np.float64)

    def get(name):
        a = spec.attributes.get(name)
        return list(a.default) if a is not None and a.default is not None else []

    runs = list(zip(get(N.SOURCE_NAMES), [int(v) for v in get(N.SOURCE_OFFSETS)], [int(v) for v in
                                                                                   get(N.SOURCE_LENGTHS)],
                    strict=False))
    return rot, tr, runs


def _held(attr_obj: Usd.Attribute, frames: int, default) -> np.ndarray:
    """An attribute's value held from each time sample to the next, at frames 0..frames-1."""
    times = attr_obj.GetTimeSamples() if attr_obj else []
    if not times:
        value = attr_obj.Get() if attr_obj and attr_obj.HasAuthoredValue() else default
        return np.broadcast_to(np.asarray(value, dtype=np.float64), (frames,) + np.shape(value)).copy()
    values = np.array([np.asarray(attr_obj.Get(t), dtype=np.float64) for t in times])
    at = np.clip(np.searchsorted(np.asarray(times), np.arange(frames) + 1e-6, side="right") - 1, 0, None)
    return values[at]


def _pieces(idx: np.ndarray, yaw: np.ndarray, off: np.ndarray) -> list[PlaybackPiece]:
    """Pieces (each playing its frames one by one, then holding) with one placement each, from per-frame timeline
    frames ``idx`` and placements ``yaw`` (radians) / ``off`` (F, 3)."""
    n = idx.size
    d = np.diff(idx)
    moved = np.any(np.diff(off, axis=0) != 0, axis=1) | (np.diff(yaw) != 0)
    held_before = np.concatenate([[False], d[:-1] == 0])
    new = np.concatenate([[True], moved | ((d != 0) & (d != 1)) | ((d == 1) & held_before)])
    starts = np.nonzero(new)[0]
    untils = np.concatenate([starts[1:] - 1, [n - 1]])
    out = []
    for a, b in zip(starts.tolist(), untils.tolist(), strict=True):
        seg = idx[a:b + 1]
        count = int(np.count_nonzero(np.diff(seg))) + 1
        out.append(PlaybackPiece(a, int(seg[0]), count, b, float(yaw[a]), off[a].copy()))
    return out


def read_scene_playback(path: str | Path) -> ScenePlayback | None:
    """The playback of a scene written with value clips (the default form), read back from its clip assets and
    each character's clip times and placement; None for a baked scene (no clips)."""
    from ..compose.playback_data import CharacterPlayback, PlaybackPlan, UnitRun, UnitsTimeline

    where, stage, chars_root = _scene_stage(path)
    t0, t1 = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    frames = int(round(t1 - t0)) + 1
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    timelines: list[UnitsTimeline] = []
    timeline_of: dict[tuple[str, str], int] = {}
    chars: list[CharacterPlayback] = []
    records: dict[str, list[tuple[int, int, int, str]]] = {}
    visibility: dict[str, list[tuple[float, str]]] = {}
    grid = np.arange(frames, dtype=np.float64) + t0
    for prim, _skel, q, sk in _animated_characters(stage, chars_root, where):
        anim = stage.GetPrimAtPath(q.GetAnimQuery().GetPrim().GetPath())
        clips = Usd.ClipsAPI(anim)
        assets, clip_prim, times = clips.ComputeClipAssetPaths(), clips.GetClipPrimPath(), clips.GetClipTimes()
        if not assets or not clip_prim or not times:
            return None
        key = (assets[0].resolvedPath, str(clip_prim))
        if key not in timeline_of:
            rot, tr, runs = _clip_arrays(Sdf.Layer.FindOrOpen(key[0]), key[1])
            tl = UnitsTimeline(sk)
            for name, off, n in runs or [("units", 0, len(rot))]:
                tl.add(UnitRun(name, rot[off:off + n], tr[off:off + n] * mpu, blend=not _is_unit(name)))
            timeline_of[key] = len(timelines)
            timelines.append(tl)
        ct = np.asarray(times, dtype=np.float64)
        idx = np.rint(np.interp(grid, ct[:, 0], ct[:, 1])).astype(np.int64)
        xf = UsdGeom.Xformable(prim)
        ops = {op.GetOpName(): op.GetAttr() for op in xf.GetOrderedXformOps()}
        scale = float(_held(ops.get("xformOp:scale"), 1, (1.0, 1.0, 1.0))[0][0])
        yaw = np.radians(_held(ops.get("xformOp:rotateY"), frames, 0.0))
        off = _held(ops.get("xformOp:translate"), frames, (0.0, 0.0, 0.0)) * (mpu / scale)
        name = str(authored(prim, N.CHARACTER_NAME, prim.GetName()))
        cp = CharacterPlayback(name, prim.GetName(), timeline_of[key], pieces=_pieces(idx, yaw, off), scale=scale)
        cp.segment_units = [str(u) for u in authored(anim, N.SEGMENT_UNITS, [])]
        cp.segment_starts = [int(v) for v in authored(anim, N.SEGMENT_STARTS, [])]
        cp.segment_ends = [int(v) for v in authored(anim, N.SEGMENT_ENDS, [])]
        cp.segment_patches = [str(v) for v in authored(anim, N.SEGMENT_PATCHES, [])]
        if not (len(cp.segment_units) == len(cp.segment_starts) == len(cp.segment_ends) == len(cp.segment_patches)):
            cp.segment_units, cp.segment_starts, cp.segment_ends, cp.segment_patches = [], [], [], []
        # only segments that start after frame 0 say where their key frames fall (see read_scene_sources)
        records[name] = [(s, 0 if s > 0 else 10**9, e, p) for s, e, p in
                         zip(cp.segment_starts, cp.segment_ends, cp.segment_patches, strict=True)]
        chars.append(cp)
        v = prim.GetAttribute("visibility")
        visibility[prim.GetName()] = [(float(t), str(v.Get(t))) for t in v.GetTimeSamples()] if v else []
    if not chars:
        raise UsdInteractError("the scene has no characters", where=where, prim=N.CHARACTERS)
    roles_of = {tl.skeleton.joint_names[j]: r for tl in timelines for r, j in tl.skeleton.roles.items()}
    events, ev_layer, seed, arena = _scene_extras(stage, path, {c.key: c.name for c in chars})
    return ScenePlayback(PlaybackPlan(frames, timelines, chars), records, visibility, stage.GetTimeCodesPerSecond(),
                         events, _attack_units(stage, roles_of), ev_layer, seed, arena)


def _is_unit(run: str) -> bool:
    """Is a clip run a library unit's (not one the playback planner made: junction blends, planted feet)?"""
    return not run.startswith(("blend_", "feet_"))


def sources_playback(sources: SceneSources) -> ScenePlayback:
    """:class:`ScenePlayback` of a scene read back baked (:func:`read_scene_sources`): each character its own run."""
    from ..retarget.playback import baked_plan

    return ScenePlayback(baked_plan(sources.characters, sources.frames),
                         {c.name: list(c.segments) for c in sources.characters}, sources.visibility, sources.fps,
                         sources.events, sources.attack_units, sources.events_layer, sources.seed, sources.arena)


def stage_role_paths(path: str | Path, roles: tuple[str, ...] = ("hips", "neck")
                     ) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
    """Per scene character (its ``usdinteract:characterName``), the world paths (F, len(roles), 3) in metres of
    the joints of ``roles`` as the stage plays them (UsdSkel, the roles its Skeleton records), whether it is
    visible (F,) at each frame, and its ``usdinteract:bodySize`` (1: the library skeleton's body). Characters
    whose Skeleton records none of those roles are left out."""
    from .skel_io import joint_world_positions, recorded_roles, scene_skeletons, visible_frames

    stage = open_stage(path)
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    frames = np.arange(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)
    cache, xf = UsdSkel.Cache(), UsdGeom.XformCache()
    out = {}
    for prim, skel_prim, query in scene_skeletons(stage, cache):
        have = recorded_roles(skel_prim)
        if not all(r in have for r in roles):
            continue
        shown = visible_frames(prim, frames)
        pos = joint_world_positions(query, skel_prim, frames, xf)[:, [have[r] for r in roles]] * mpu
        name = authored(prim, N.CHARACTER_NAME)
        size = authored(prim, BODY_SIZE_ATTR)
        out[str(name) if name is not None else prim.GetName()] = (pos, shown, float(size) if size is not None else 1.0)
    return out


def retarget_layers(output: str | Path) -> dict[str, Path]:
    """The layers a retargeted scene writes: root, layout, anim."""
    root = Path(output)
    return {"root": root, "layout": scene_layer_path(root, "layout"), "anim": scene_layer_path(root, "anim")}


def _over(parent: Sdf.PrimSpec, rel_path: str) -> Sdf.PrimSpec:
    cur = parent
    for part in rel_path.split("/"):
        child = cur.nameChildren.get(part)
        cur = child if child is not None else Sdf.PrimSpec(cur, part, Sdf.SpecifierOver)
    return cur


def _author_looks(spec: Sdf.PrimSpec, meshes: list[str], materials: list[str], selected: int) -> None:
    """The ``look`` variantSet: the asset's own materials, or one palette material bound to every mesh."""
    vset = Sdf.VariantSetSpec(spec, LOOK_SET)
    Sdf.VariantSpec(vset, ASSET_LOOK)
    for i, mat in enumerate(materials):
        v = Sdf.VariantSpec(vset, material_name(i))
        for m in meshes:
            bind_material(_over(v.primSpec, m), mat)
    spec.variantSetNameList.prependedItems = [LOOK_SET]
    spec.variantSelections[LOOK_SET] = material_name(selected % len(materials))


def _local_box(asset: CharacterAsset, world: np.ndarray, reach: float) -> np.ndarray:
    """(2, 3) box in the character prim's space around joint positions ``world`` (F, J, 3), padded by
    ``reach`` (how far skinned points get from their joints)."""
    lo, hi = world.reshape(-1, 3).min(0) - reach - _PAD, world.reshape(-1, 3).max(0) + reach + _PAD
    corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    local = corners @ np.linalg.inv(asset.root_xform)
    return np.array([local[:, :3].min(0), local[:, :3].max(0)])


def _author_samples(layer: Sdf.Layer, spec: Sdf.PrimSpec, rot: np.ndarray, tr: np.ndarray, sc: np.ndarray) -> None:
    t_spec = attr(spec, "translations", VT.Float3Array)
    r_spec = attr(spec, "rotations", VT.QuatfArray)
    s_spec = attr(spec, "scales", VT.Half3Array)
    trans = np.ascontiguousarray(tr, dtype=np.float32)
    rots = np.ascontiguousarray(rot, dtype=np.float32)
    scales = np.ascontiguousarray(sc, dtype=np.float16)
    for f in range(rot.shape[0]):  # one time sample per frame is inherent to USD; each a bulk copy
        t = float(f)
        layer.SetTimeSample(t_spec.path, t, Vt.Vec3fArray.FromNumpy(trans[f]))
        layer.SetTimeSample(r_spec.path, t, Vt.QuatfArray.FromNumpy(rots[f]))
        layer.SetTimeSample(s_spec.path, t, Vt.Vec3hArray.FromNumpy(scales[f]))


def _new_layer_fn(fps: float, frames: int):
    end = float(max(frames - 1, 0))

    def new(ext: str, doc: str, is_root: bool = False, default: str = "Scene", last: float = end) -> Sdf.Layer:
        layer = Sdf.Layer.CreateAnonymous(f".{ext}")
        set_layer_metadata(layer, fps, default_prim=default, start=0.0, end=last, root=is_root, doc=doc)
        return layer
    return new


def _root_and_layout(root: Path, new, events_layer: Path | None, seed, arena, subs: list[str]):
    top = new("usda", "usdinteract scene stage (retargeted onto character assets)", True)
    if events_layer is not None:  # strongest, as in the original: the same character order
        subs = [relative_asset_path(events_layer, root.parent), *subs]
    top.subLayerPaths = subs
    spec = define_prim(top, N.SCENE, "Xform")
    spec.SetInfo("kind", "assembly")
    if seed is not None:
        attr(spec, N.SCENE_SEED, VT.Int, int(seed), custom=True, uniform=True)
    if arena is not None:
        attr(spec, N.SCENE_ARENA, VT.Float2, Gf.Vec2f(*arena), custom=True, uniform=True)
    return top


def _author_cast(layout: Sdf.Layer, anim: Sdf.Layer, c: CharacterClip, a: CharacterAsset, ref: str,
                 looks: list[str], colour: int, size: float | None, visibility: list[tuple[float, str]]
                 ) -> tuple[Sdf.PrimSpec, Sdf.PrimSpec]:
    """The character's SkelRoot over its asset (binding, roles, records, ``visibility``, looks; ``size`` its
    body against the library skeleton's) and its SkelAnimation spec (joints and segment records; the motion
    and the placement are the caller's)."""
    path = f"{N.CHARACTERS}/{c.key}"
    ch = define_prim(layout, path, "SkelRoot", apis=["SkelBindingAPI"])
    ch.referenceList.prependedItems = [Sdf.Reference(ref, Sdf.Path(a.prim))]
    ch.SetInfo("kind", "component")
    rel(ch, "skel:animationSource", [f"{N.ANIMATIONS}/{c.key}"])
    skel_rel = str(Sdf.Path(a.skel_path).MakeRelativePath(Sdf.Path(a.prim)))
    if skel_rel != ".":  # the asset's Skeleton may bind an animation of its own: this one wins
        skel_over = Sdf.CreatePrimInLayer(layout, f"{path}/{skel_rel}")
        apply_api(skel_over, "SkelBindingAPI")
        rel(skel_over, "skel:animationSource", [f"{N.ANIMATIONS}/{c.key}"])
        # the roles found for the asset, as the project's own skeletons carry them (info, check: feet)
        roles = sorted(a.skeleton.roles.items())
        attr(skel_over, N.ROLE_NAMES, VT.StringArray, Vt.StringArray([r for r, _ in roles]), custom=True,
             uniform=True)
        attr(skel_over, N.ROLE_JOINTS, VT.IntArray, Vt.IntArray([int(j) for _, j in roles]), custom=True,
             uniform=True)
    attr(ch, N.CHARACTER_NAME, VT.String, c.name, custom=True, uniform=True)
    attr(ch, ASSET_ATTR, VT.Asset, Sdf.AssetPath(ref), custom=True, uniform=True)
    attr(ch, HEIGHT_ATTR, VT.Double, float(c.height), custom=True, uniform=True)
    if size is not None:
        attr(ch, BODY_SIZE_ATTR, VT.Double, float(size), custom=True, uniform=True)
    if visibility:
        v = attr(ch, "visibility", VT.Token)
        for t, val in visibility:
            layout.SetTimeSample(v.path, t, val)
    _author_looks(ch, a.meshes, looks, colour)
    aspec = define_prim(anim, f"{N.ANIMATIONS}/{c.key}", "SkelAnimation")
    attr(aspec, "joints", VT.TokenArray, Vt.TokenArray(a.joint_tokens), uniform=True)
    attr(aspec, N.SEGMENT_UNITS, VT.StringArray, Vt.StringArray(c.segment_units), custom=True, uniform=True)
    attr(aspec, N.SEGMENT_STARTS, VT.IntArray, Vt.IntArray(c.segment_starts), custom=True, uniform=True)
    attr(aspec, N.SEGMENT_ENDS, VT.IntArray, Vt.IntArray(c.segment_ends), custom=True, uniform=True)
    attr(aspec, N.SEGMENT_PATCHES, VT.StringArray, Vt.StringArray(c.segment_patches), custom=True, uniform=True)
    return ch, aspec


def _save(layers: dict[str, Sdf.Layer], targets: dict[str, Path], remove_stale: tuple[Path, ...],
          extra: dict[str, tuple[Path, Sdf.Layer]] | None = None) -> None:
    """Save ``layers`` at ``targets`` and ``extra`` (kind -> (path, layer)) in one atomic commit (``targets``
    gains the extra kinds), then remove ``remove_stale``."""
    for kind, (path, layer) in (extra or {}).items():
        layers = {**layers, kind: layer}
        targets[kind] = Path(path)
    with atomic_dir_outputs(list(targets.values())) as tmp:
        for kind, layer in layers.items():
            save_layer_as(layer, tmp[targets[kind]])
    for stale in remove_stale:
        if stale.exists() and stale not in targets.values():
            os.remove(stale)


def _begin(output: str | Path, layers_of, playback: RetargetedPlayback, assets: list[CharacterAsset], fps: float,
           events_layer: Path | None, seed: int | None, arena, anim_doc: str):
    """A retargeted scene's write begun: (root path, its layers' paths, a layer maker, root layer, layout layer,
    anim layer, the assets' relative paths); a one-line error for a root that is not .usda."""
    root = Path(output)
    if root.suffix != ".usda":
        raise UsdInteractError("the scene root layer must be a .usda file", where=root)
    root.parent.mkdir(parents=True, exist_ok=True)
    targets = layers_of(root)
    new = _new_layer_fn(fps, playback.frames)
    top = _root_and_layout(root, new, events_layer, seed, arena,
                           [f"./{targets['layout'].name}", f"./{targets['anim'].name}"])
    layout = new("usda", "usdinteract scene: characters referencing their assets, placement, looks")
    anim = new("usdc", anim_doc)
    return root, targets, new, top, layout, anim, [relative_asset_path(a.file, root.parent) for a in assets]


def _scaffold(layout: Sdf.Layer, anim: Sdf.Layer) -> list[str]:
    """The scene's prims both forms author first (looks, the characters' group, the animations' scope); the
    palette materials' paths."""
    define_prim(layout, N.SCENE, "Xform")
    looks = author_palette(layout, f"{N.SCENE}/{LOOKS}", len(PALETTE_SRGB))
    grp = define_prim(layout, N.CHARACTERS, "Xform")
    grp.SetInfo("kind", "group")
    define_prim(anim, N.SCENE, "Xform")
    define_prim(anim, N.ANIMATIONS, "Scope")
    return looks


def write_retargeted_scene(output: str | Path, playback: RetargetedPlayback, assets: list[CharacterAsset],
                           fps: float, events_layer: Path | None, seed: int | None,
                           arena: tuple[float, float] | None, visibility: dict[str, list[tuple[float, str]]],
                           remove_stale: tuple[Path, ...] = (),
                           extra: dict[str, tuple[Path, Sdf.Layer]] | None = None) -> RetargetWriteReport:
    """Write the retargeted scene at ``output`` (root, layout, anim baked; events by reference), atomically.

    Every character's motion baked from its clip (one sample per frame, its
    height the root joints' scale); ``visibility`` by prim key;
    ``remove_stale`` are files of an earlier write the new root no longer
    uses (removed after the commit); ``extra`` (kind -> (path, layer)) are saved in
    the same commit (the events layer of a scene composed onto the assets).
    """
    t_start = time.perf_counter()
    root, targets, new, top, layout, anim, refs = _begin(
        output, retarget_layers, playback, assets, fps, events_layer, seed, arena,
        "usdinteract scene: retargeted SkelAnimation per character (baked, asset joint order)")
    with Sdf.ChangeBlock():
        looks = _scaffold(layout, anim)
        for i, c in enumerate(playback.characters):
            k = playback.clips[c.clip].asset
            a = assets[k]
            m = playback.motion(c)
            ch, aspec = _author_cast(layout, anim, c, a, refs[k], looks, i, playback.sizes.get(c.name),
                                     visibility.get(c.key, []))
            attr(ch, "xformOp:transform", VT.Matrix4d, Gf.Matrix4d(*a.root_xform.ravel().tolist()))
            attr(ch, "xformOpOrder", VT.TokenArray, Vt.TokenArray(["xformOp:transform"]), uniform=True)
            _, wp = m.world()
            author_extents_hint(ch, _local_box(a, wp, float(a.joint_radius.max()) * m.scale))
            rot, tr, sc = asset_matrices(a, m.rotations, m.translations, m.scale)
            _author_samples(anim, aspec, rot, tr, sc)
    _save({"root": top, "layout": layout, "anim": anim}, targets, remove_stale, extra)
    return _report(root, targets, playback, assets, t_start, reuse=False)


def _report(root: Path, targets: dict[str, Path], playback: RetargetedPlayback, assets: list[CharacterAsset],
            t_start: float, reuse: bool) -> RetargetWriteReport:
    per_asset = {a.label: sum(playback.clips[c.clip].asset == k for c in playback.characters)
                 for k, a in enumerate(assets)}
    hs = [c.height for c in playback.characters]
    return RetargetWriteReport(root, targets, len(playback.characters), playback.frames, [a.label for a in assets],
                               per_asset, (float(min(hs)), float(max(hs))), time.perf_counter() - t_start,
                               reuse=reuse, layer_bytes={k: p.stat().st_size for k, p in targets.items()})


def reused_layers(output: str | Path) -> dict[str, Path]:
    """The layers a retargeted scene with per-asset value clips writes: root, layout, anim, units, manifest."""
    root = Path(output)
    return {**retarget_layers(root), "units": scene_layer_path(root, "units"),
            "units_manifest": scene_layer_path(root, "units_manifest")}


def _visibility(ch, frames: int) -> list[tuple[float, str]]:
    """A Scene character's visibility samples (as the scene writer authors them)."""
    vis: list[tuple[float, str]] = []
    if ch.enter > 0:
        vis += [(0.0, "invisible"), (float(ch.enter), "inherited")]
    if ch.exit is not None and ch.exit < frames - 1:
        if not vis:
            vis.append((0.0, "inherited"))
        vis.append((float(ch.exit + 1), "invisible"))
    return vis


def scene_visibility(scene: Scene, keys: dict[str, str]) -> dict[str, list[tuple[float, str]]]:
    """Prim key -> visibility samples of each Scene character (``keys`` name -> key), as the scene writer
    authors them."""
    return {keys[c.name]: _visibility(c, scene.frames) for c in scene.characters if c.name in keys}


def write_retargeted_reused(output: str | Path, playback: RetargetedPlayback, assets: list[CharacterAsset],
                            fps: float, events_layer: Path | None, seed: int | None,
                            arena: tuple[float, float] | None, visibility: dict[str, list[tuple[float, str]]],
                            remove_stale: tuple[Path, ...] = (),
                            extra: dict[str, tuple[Path, Sdf.Layer]] | None = None) -> RetargetWriteReport:
    """Write a retargeted scene whose characters play their asset's shared clip (value clips), atomically.

    Each asset's retargeted units (``playback.clips``) are stored once in
    ``SCENE_units.usdc`` (/Units/Asset_<k>, the asset's joint order and
    units, its root joints at the clip's scale); each character's
    SkelAnimation sequences its clip by ``clipTimes``, and its SkelRoot
    carries its placement (translate + rotateY per piece, as the scene
    writer's), its size (a uniform scale) and the asset's axes and units.
    """
    t_start = time.perf_counter()
    root, targets, new, top, layout, anim, refs = _begin(
        output, reused_layers, playback, assets, fps, events_layer, seed, arena,
        "usdinteract scene: SkelAnimation per character, sequenced from its asset's shared clip")
    frames = playback.frames
    length = max(c.length for c in playback.clips)
    units = new("usdc", "usdinteract scene: each asset's retargeted units once (value clip asset)", default="Units",
                last=float(length - 1))
    manifest = new("usda", "usdinteract scene: value clip manifest", default="Units", last=float(length - 1))
    clip_paths = Sdf.AssetPathArray([Sdf.AssetPath(f"./{targets['units'].name}")])
    manifest_path = Sdf.AssetPath(f"./{targets['units_manifest'].name}")
    active = Vt.Vec2dArray.FromNumpy(np.zeros((1, 2)))
    boxes = []
    with Sdf.ChangeBlock():
        define_prim(units, N.UNITS, "Scope")
        define_prim(manifest, N.UNITS, "Scope")
        for k, clip in enumerate(playback.clips):
            a = assets[clip.asset]
            path = f"{N.UNITS}/Asset_{k}"
            spec = define_prim(units, path, "SkelAnimation")
            attr(spec, "joints", VT.TokenArray, Vt.TokenArray(a.joint_tokens), uniform=True)
            rot, tr = clip.arrays()
            q, t, sc = asset_matrices(a, rot, tr, clip.scale)
            _author_samples(units, spec, q, t, sc)
            attr(spec, N.SOURCE_NAMES, VT.StringArray, Vt.StringArray([r[0] for r in clip.runs]), custom=True,
                 uniform=True)
            attr(spec, N.SOURCE_OFFSETS, VT.IntArray, Vt.IntArray([r[1] for r in clip.runs]), custom=True,
                 uniform=True)
            attr(spec, N.SOURCE_LENGTHS, VT.IntArray, Vt.IntArray([r[2] for r in clip.runs]), custom=True,
                 uniform=True)
            m = define_prim(manifest, path, "SkelAnimation")
            attr(m, "translations", VT.Float3Array)
            attr(m, "rotations", VT.QuatfArray)
            attr(m, "scales", VT.Half3Array)
            # every clip frame's joints in the characters' own space: each one's box is over the frames it shows
            boxes.append(forward_kinematics(clip.skeleton, rot, tr)[1])
        looks = _scaffold(layout, anim)
        for i, c in enumerate(playback.characters):
            clip = playback.clips[c.clip]
            a = assets[clip.asset]
            ch, aspec = _author_cast(layout, anim, c, a, refs[clip.asset], looks, i, playback.sizes.get(c.name),
                                     visibility.get(c.key, []))
            # placed as the scene writer places its characters, its size a uniform scale, then the asset's axes
            attr(ch, "xformOp:transform", VT.Matrix4d, Gf.Matrix4d(*a.root_xform.ravel().tolist()))
            author_placement(layout, ch, *c.placement_keys(), scale=c.scale, then=["xformOp:transform"])
            idx, _ = c.frame_map(frames)
            author_extents_hint(ch, _local_box(a, boxes[c.clip][np.unique(idx)],
                                               float(a.joint_radius.max()) * clip.scale))
            aspec.SetInfo("clips", {"default": {
                "assetPaths": clip_paths, "primPath": f"{N.UNITS}/Asset_{c.clip}", "active": active,
                "times": Vt.Vec2dArray.FromNumpy(c.clip_times()), "manifestAssetPath": manifest_path,
            }})
    _save({"root": top, "layout": layout, "anim": anim, "units": units, "units_manifest": manifest}, targets,
          remove_stale, extra)
    return _report(root, targets, playback, assets, t_start, reuse=True)


__all__ = ["ASSET_LOOK", "LOOK_SET", "RetargetWriteReport", "ScenePlayback", "SceneSources", "read_scene_playback",
           "read_scene_sources", "retarget_layers", "reused_layers", "scene_visibility",
           "sources_playback", "stage_role_paths", "write_retargeted_reused", "write_retargeted_scene"]
