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
  character on the asset's joint order, baked (one sample per frame, in the
  asset's own skeleton space and units; a character's height is the root
  joints' scale), with the writer's segment records.
- the original scene's events layer, by relative path: events keep their
  rels to the same character paths and the library.

Value-clip reuse of retargeted units is not written: the retargeted motion
is baked (feet and strikes are solved per character, in scene space).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

from ..actions.library import MotionLibrary
from ..atomic import atomic_dir_outputs
from ..compose.scene import Scene
from ..errors import UsdInteractError
from ..palette import PALETTE_SRGB
from ..retarget.scene import RetargetedScene, SourceCharacter
from . import names as N
from . import schema as S
from .bodies import author_extents_hint
from .character_assets import CharacterAsset, asset_matrices
from .looks import LOOKS, apply_api, author_palette, bind_material, material_name
from .scene_io import scene_layer_path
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


def read_scene_sources(path: str | Path) -> SceneSources:
    """Every character of a composed scene stage as played (through UsdSkel: value clips, placement), with
    one-line errors naming the file and prim."""
    where = str(path)
    stage = open_stage(path)
    chars_root = stage.GetPrimAtPath(N.CHARACTERS)
    if not chars_root:
        raise UsdInteractError(f"not a scene stage (no {N.CHARACTERS})", where=where)
    t0, t1 = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    times = [Usd.TimeCode(float(t)) for t in np.arange(t0, t1 + 0.5)]
    cache, xf = UsdSkel.Cache(), UsdGeom.XformCache()
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    chars: list[SourceCharacter] = []
    vis: dict[str, list[tuple[float, str]]] = {}
    ends: dict[str, list[int]] = {}
    roles_of: dict[str, str] = {}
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
        sk = _skeleton_from_prim(skel, parents, rq, rt * mpu, mpu)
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
    name_of = {c.key: c.name for c in chars}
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
    return SceneSources(Path(path), stage.GetTimeCodesPerSecond(), len(times), chars, vis, ends, events,
                        _attack_units(stage, roles_of), ev_layer if ev_layer.is_file() else None,
                        None if seed is None else int(seed), None if arena is None else (float(arena[0]),
                                                                                          float(arena[1])))


def scene_sources(scene: Scene, library: MotionLibrary, root: str | Path) -> SceneSources:
    """:class:`SceneSources` of a composed Scene just written at ``root`` (``write_scene``): the motion read
    back as the stage plays it (cheaper than planning the playback again), each segment's first unit frame
    from the Scene (the stage records only where segments start), the attack units from ``library``."""
    src = read_scene_sources(root)
    by_name = {c.name: c for c in scene.characters}
    for c in src.characters:
        ch = by_name.get(c.name)
        if ch is None:
            continue
        segs = []
        for unit, (s, _, e, patch) in zip(c.segment_units, c.segments, strict=True):
            sg = next((g for g in ch.segments if g.unit == unit and (g.start == s or (g.start < 0 and s == 0))), None)
            segs.append((s, int(sg.first) + (s - int(sg.start)) if sg is not None else 10**9, e, patch))
        c.segments = segs
    for u in library.units:
        clip = library.clips.get(u.clip)
        if u.key_frame is None or not u.effector or clip is None:
            continue
        roles = {clip.skeleton.joint_names[j]: r for r, j in clip.skeleton.roles.items()}
        if u.effector in roles:
            src.attack_units[u.name] = (int(u.key_frame) - int(u.start), roles[u.effector])
    return src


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


def write_retargeted_scene(output: str | Path, sources: SceneSources, assets: list[CharacterAsset],
                           assignment: np.ndarray, result: RetargetedScene,
                           remove_stale: tuple[Path, ...] = ()) -> RetargetWriteReport:
    """Write the retargeted scene at ``output`` (root, layout, anim; events by reference), atomically.

    ``assignment[i]`` is the asset of ``sources.characters[i]``;
    ``remove_stale`` are files of an earlier write the new root no longer
    uses (removed after the commit).
    """
    t_start = time.perf_counter()
    root = Path(output)
    if root.suffix != ".usda":
        raise UsdInteractError("the scene root layer must be a .usda file", where=root)
    root.parent.mkdir(parents=True, exist_ok=True)
    targets = retarget_layers(root)
    fps, frames = sources.fps, sources.frames
    end = float(max(frames - 1, 0))

    def new(ext: str, doc: str, is_root: bool = False) -> Sdf.Layer:
        layer = Sdf.Layer.CreateAnonymous(f".{ext}")
        set_layer_metadata(layer, fps, default_prim="Scene", start=0.0, end=end, root=is_root, doc=doc)
        return layer

    top = new("usda", "usdinteract scene stage (retargeted onto character assets)", True)
    subs = [f"./{targets['layout'].name}", f"./{targets['anim'].name}"]
    if sources.events_layer is not None:  # strongest, as in the original: the same character order
        subs.insert(0, relative_asset_path(sources.events_layer, root.parent))
    top.subLayerPaths = subs
    spec = define_prim(top, N.SCENE, "Xform")
    spec.SetInfo("kind", "assembly")
    if sources.seed is not None:
        attr(spec, N.SCENE_SEED, VT.Int, int(sources.seed), custom=True, uniform=True)
    if sources.arena is not None:
        attr(spec, N.SCENE_ARENA, VT.Float2, Gf.Vec2f(*sources.arena), custom=True, uniform=True)

    layout = new("usda", "usdinteract scene: characters referencing their assets, placement, looks")
    anim = new("usdc", "usdinteract scene: retargeted SkelAnimation per character (baked, asset joint order)")
    refs = [relative_asset_path(a.file, root.parent) for a in assets]
    with Sdf.ChangeBlock():
        define_prim(layout, N.SCENE, "Xform")
        looks = author_palette(layout, f"{N.SCENE}/{LOOKS}", len(PALETTE_SRGB))
        grp = define_prim(layout, N.CHARACTERS, "Xform")
        grp.SetInfo("kind", "group")
        define_prim(anim, N.SCENE, "Xform")
        define_prim(anim, N.ANIMATIONS, "Scope")
        for i, c in enumerate(sources.characters):
            a = assets[int(assignment[i])]
            m = result.motions[c.key]
            path = f"{N.CHARACTERS}/{c.key}"
            ch = define_prim(layout, path, "SkelRoot", apis=["SkelBindingAPI"])
            ch.referenceList.prependedItems = [Sdf.Reference(refs[int(assignment[i])], Sdf.Path(a.prim))]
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
            attr(ch, ASSET_ATTR, VT.Asset, Sdf.AssetPath(refs[int(assignment[i])]), custom=True, uniform=True)
            attr(ch, HEIGHT_ATTR, VT.Double, float(m.scale), custom=True, uniform=True)
            if c.name in result.sizes:
                attr(ch, BODY_SIZE_ATTR, VT.Double, float(result.sizes[c.name]), custom=True, uniform=True)
            attr(ch, "xformOp:transform", VT.Matrix4d, Gf.Matrix4d(*a.root_xform.ravel().tolist()))
            attr(ch, "xformOpOrder", VT.TokenArray, Vt.TokenArray(["xformOp:transform"]), uniform=True)
            _, wp = m.world()
            author_extents_hint(ch, _local_box(a, wp, float(a.joint_radius.max()) * m.scale))
            samples = sources.visibility.get(c.key, [])
            if samples:
                v = attr(ch, "visibility", VT.Token)
                for t, val in samples:
                    layout.SetTimeSample(v.path, t, val)
            _author_looks(ch, a.meshes, looks, i)
            aspec = define_prim(anim, f"{N.ANIMATIONS}/{c.key}", "SkelAnimation")
            attr(aspec, "joints", VT.TokenArray, Vt.TokenArray(a.joint_tokens), uniform=True)
            rot, tr, sc = asset_matrices(a, m.rotations, m.translations, m.scale)
            _author_samples(anim, aspec, rot, tr, sc)
            attr(aspec, N.SEGMENT_UNITS, VT.StringArray, Vt.StringArray(c.segment_units), custom=True, uniform=True)
            attr(aspec, N.SEGMENT_STARTS, VT.IntArray, Vt.IntArray([s[0] for s in c.segments]), custom=True,
                 uniform=True)
            attr(aspec, N.SEGMENT_ENDS, VT.IntArray, Vt.IntArray(sources.segment_ends.get(c.key, [s[2] for s in
                                                                                              c.segments])),
                 custom=True, uniform=True)
            attr(aspec, N.SEGMENT_PATCHES, VT.StringArray, Vt.StringArray([s[3] for s in c.segments]), custom=True,
                 uniform=True)
    layers = {"root": top, "layout": layout, "anim": anim}
    with atomic_dir_outputs(list(targets.values())) as tmp:
        for kind, layer in layers.items():
            save_layer_as(layer, tmp[targets[kind]])
    for stale in remove_stale:
        if stale.exists() and stale not in targets.values():
            os.remove(stale)
    per_asset = {a.label: int(np.sum(np.asarray(assignment) == k)) for k, a in enumerate(assets)}
    hs = [result.motions[c.key].scale for c in sources.characters]
    return RetargetWriteReport(root, targets, len(sources.characters), frames, [a.label for a in assets], per_asset,
                               (float(min(hs)), float(max(hs))), time.perf_counter() - t_start,
                               layer_bytes={k: p.stat().st_size for k, p in targets.items()})


__all__ = ["ASSET_LOOK", "LOOK_SET", "RetargetWriteReport", "SceneSources", "read_scene_sources",
           "retarget_layers", "scene_sources", "stage_role_paths", "write_retargeted_scene"]
