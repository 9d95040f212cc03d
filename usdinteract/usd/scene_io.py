"""The layered scene stage: every character of a composed Scene as UsdSkel, events as InteractionEvents.

``SCENE.usda`` (defaultPrim /Scene) sublayers, strongest first:

- ``SCENE_events.usda``: one ``UsdInteractInteractionEvent`` per used patch
  under /Scene/Events (rels ``patch``, ``characters``; ``startTime``,
  ``endTime``), and /Scene/Library, a ``class`` prim referencing the
  library's /Library. A class is abstract: the default traversal (renderers,
  validators, the preview) skips it, so the library's own SkelRoots never
  show up as scene characters, yet the events' ``patch`` targets resolve and
  keep their rels into the library's units intact (a reference of
  /Library/Patches alone would cut the patches' rels to /Library/Actions).
- ``SCENE_layout.usda``: /Scene/Characters/<name>, a SkelRoot (kind
  ``component``, ``extentsHint`` the box its body fills over the whole
  animation) referencing a body asset in ``SCENE_character.usda`` (Skeleton +
  a box-limb Mesh with smooth normals, rigidly skinned one joint per vertex).
  The per-character binding ``skel:animationSource`` sits on the character's
  root (SkelBindingAPI) and is inherited by the asset's Skeleton, so every
  character of one skeleton shares the bind state (skeleton, mesh, primvars)
  while playing its own SkelAnimation. The root transform (xformOp translate
  + rotateY) carries each segment's ground placement. /Scene/Looks holds a
  UsdPreviewSurface material per character colour (the preview palette),
  bound to the character's body.

  By default the characters are *not* instanceable: every UsdSkel consumer
  (Blender, UsdSkelBakeSkinning, renderer delegates) poses each one from its
  own binding. ``instanceable=True`` marks them instanceable, UsdSkel's
  documented crowd pattern: Hydra draws one shared prototype, instanced
  (lighter in usdview for big crowds; the layers weigh the same), but tools
  that drop a per-instance binding (Blender 5) show one static figure; the
  material is then bound on the instance root, the one place an instance
  can differ.
- ``SCENE_anim.usdc``: /Scene/Animations/<name> SkelAnimation per character.
  A scene composed in tiles (:mod:`usdinteract.compose.tiles`) has one such
  layer per tile instead, ``SCENE_anim_t00.usdc``..., each with its own clip
  asset (``SCENE_units_t00.usdc`` + manifest), all sublayered after the
  layout: muting a tile's layer freezes that region, and the tiles' layers
  are planned and written in parallel.

With ``reuse=True`` (default) no joint sample is baked per character: each
used unit's motion, normalized to start at the origin facing +Z, is stored
once in ``SCENE_units.usdc`` (all units concatenated along time in one
SkelAnimation per skeleton topology, /Units/Anim_<k>: clips of one mocap set
whose rest offsets differ still share an asset, each unit keeping its own
bone offsets in its joint translations), and every character's
SkelAnimation sequences it with value clips (one asset; ``clipTimes`` maps
scene frames to the unit's frames, holds are flat runs, unit changes are
jump discontinuities so sub-frame samples never pass through other units).
``joints`` stays on the anchoring SkelAnimation; the clips carry only the
translations/rotations/scales samples (``SCENE_units_manifest.usda`` says so).
Junctions whose pose jump exceeds ``blend_tolerance`` (real mocap; the
built-in units meet in identical poses) get a short baked blend clip: the
next unit's first frames plus a smoothstep-decaying offset to the previous
pose, appended to the same units timeline. ``reuse=False`` writes the same
motion fully baked (joint samples per frame, identity root transform).

What plays when (units timelines, pieces, blends, baking) is planned by
:mod:`usdinteract.compose.playback`, the body mesh made by
:mod:`usdinteract.compose.body`; this module only writes and reads layers.
"""

from __future__ import annotations

import os
import re
import tempfile
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

from ..actions.library import MotionLibrary
from ..atomic import atomic_dir_outputs
from ..compose.body import union_bounds
from ..compose.playback import CharacterPlayback, PlaybackPlan, bake_character, plan_playback, skeleton_key
from ..compose.scene import Scene, SceneCharacter, SceneEvent
from ..errors import UsdInteractError
from ..executors import run_tasks
from ..motion.skeleton import Skeleton
from . import names as N
from . import schema as S
from .bodies import BODY, author_body, author_extents_hint, body_bounds, padded
from .looks import LOOKS, author_palette, bind_material
from .names import ANIMATIONS, ASSET_PREFIX, CHARACTERS, EVENTS, LIBRARY_REF, SCENE, UNITS
from .skel_io import author_skeleton, joint_tokens
from .stage import (
    attr,
    define_prim,
    rel,
    relative_asset_path,
    save_layer_as,
    set_layer_metadata,
    unique_names,
)

VT = Sdf.ValueTypeNames

LAYER_KINDS = {"events": "usda", "layout": "usda", "anim": "usdc", "character": "usda",
               "units": "usdc", "units_manifest": "usda"}
_SUBLAYERS = ("events", "layout", "anim")  # strongest first
_BAKED_AUTO_LIMIT = 200_000  # character-frames above which the baked size is extrapolated
SCENE_LOOKS = f"{SCENE}/{LOOKS}"


TILE_KINDS = ("anim", "units", "units_manifest")
"""The layers a tiled scene writes once per tile (``SCENE_anim_t00.usdc``...); the others stay whole."""
_TILED = re.compile(r"(anim|units|units_manifest)_t\d+")


def scene_layer_path(root: str | Path, kind: str) -> Path:
    """``SCENE.usda`` -> ``SCENE_<kind>.<ext>`` (a tile's kind, ``anim_t03``, has its whole kind's extension)."""
    root = Path(root)
    m = _TILED.fullmatch(kind)
    return root.with_name(f"{root.stem}_{kind}.{LAYER_KINDS[m.group(1) if m else kind]}")


def _tiled(kind: str, tile: str) -> str:
    return f"{kind}_{tile}" if tile else kind


def tile_layer_paths(root: str | Path, tiles: Iterable[str]) -> list[Path]:
    """Every layer a scene at ``root`` may be written to with the tiles named ``tiles`` (root first)."""
    root = Path(root)
    tiles = list(tiles)
    return [root, *(scene_layer_path(root, k) for k in LAYER_KINDS),
            *(scene_layer_path(root, _tiled(k, t)) for t in tiles if len(tiles) > 1 for k in TILE_KINDS)]


@dataclass
class SceneWriteReport:
    """What :func:`write_scene` wrote, and what the other form would weigh when that was measured.

    ``bytes_reused`` / ``bytes_baked`` are the total bytes of every layer of
    each form; the form not written is None unless ``write_scene`` was asked
    to measure it. ``baked_size_method`` says how the baked figure was
    obtained ("written" or "extrapolated from k characters": the baked
    animation layer of the first k characters written to a temp dir, scaled
    by N/k, plus the other baked layers written in full; None when not
    measured). Junction jumps are the largest joint world displacement across
    a unit change before / after blending (m). ``seconds`` is planning +
    writing this form, ``seconds_other_form`` the size measurement of the
    other one (0 when not measured). ``instanceable``: the characters were
    written instanceable. ``tile_seconds``: a tiled scene's CPU seconds planning and
    writing each tile's layers, in the worker that did (empty for one tile), of
    which ``tile_plan_seconds`` planning its playback.
    """

    root: Path
    layers: dict[str, Path]
    reuse: bool
    characters: int
    frames: int
    segments: int
    units: int
    blends: int
    events: int
    bytes_reused: int | None
    bytes_baked: int | None
    baked_size_method: str | None
    max_junction_jump: float
    max_junction_jump_blended: float
    seconds: float
    seconds_other_form: float = 0.0
    layer_bytes: dict[str, int] = field(default_factory=dict)
    instanceable: bool = False
    tile_seconds: dict[str, float] = field(default_factory=dict)
    tile_plan_seconds: dict[str, float] = field(default_factory=dict)

    @property
    def bytes_written(self) -> int:
        """Total bytes of the layers written."""
        return sum(self.layer_bytes.values())

    @property
    def size_ratio(self) -> float | None:
        """Baked bytes over reused bytes (None when the other form was not measured)."""
        if self.bytes_reused is None or self.bytes_baked is None:
            return None
        return self.bytes_baked / max(self.bytes_reused, 1)

    def size_summary(self) -> str:
        """The written form's size, then the other form's if it was measured: "1.78 MB reused vs 11.53 MB baked"."""
        if self.reuse:
            form, other, other_bytes = "reused", "baked", self.bytes_baked
        else:
            form, other, other_bytes = "baked", "reused", self.bytes_reused
        text = f"{self.bytes_written / 1e6:.2f} MB {form}"
        if other_bytes is not None:
            text += f" vs {other_bytes / 1e6:.2f} MB {other}"
            if self.reuse:  # the reused form, when measured, is always written in full
                text += f" ({self.baked_size_method})"
        return text


# --- the body asset -------------------------------------------------------------
def _author_asset(layer: Sdf.Layer, path: str, skeleton: Skeleton) -> None:
    root = define_prim(layer, path, "SkelRoot")
    root.SetInfo("kind", "component")
    skel_path = f"{path}/{N.SKEL}"
    author_skeleton(layer, skel_path, skeleton)
    author_body(layer, f"{path}/{BODY}", skeleton, skel_path)
    rest = body_bounds(skeleton, skeleton.rest_rotations[None], skeleton.rest_translations[None])
    author_extents_hint(root, padded(rest[0]))


# --- layers ---------------------------------------------------------------------
def _skeletons(plan: PlaybackPlan) -> list[Skeleton]:
    return [tl.skeleton for tl in plan.timelines]


def _new_layer(ext: str, fps: float, default_prim: str, frames: int, doc: str, root: bool = False) -> Sdf.Layer:
    layer = Sdf.Layer.CreateAnonymous(f".{ext}")
    set_layer_metadata(layer, fps, default_prim=default_prim, start=0.0, end=float(max(frames - 1, 0)),
                       root=root, doc=doc)
    return layer


def _root_layer(root: Path, scene: Scene, sublayers: Sequence[str] = _SUBLAYERS) -> Sdf.Layer:
    layer = _new_layer("usda", scene.fps, "Scene", scene.frames, "usdinteract scene stage", root=True)
    layer.subLayerPaths = [f"./{scene_layer_path(root, k).name}" for k in sublayers]
    spec = define_prim(layer, SCENE, "Xform")
    spec.SetInfo("kind", "assembly")
    attr(spec, N.SCENE_SEED, VT.Int, int(scene.seed), custom=True, uniform=True)
    attr(spec, N.SCENE_ARENA, VT.Float2, Gf.Vec2f(*(float(v) for v in scene.arena)), custom=True, uniform=True)
    return layer


def _character_layer(root: Path, scene: Scene, skeletons: Sequence[Skeleton]) -> Sdf.Layer:
    layer = _new_layer("usda", scene.fps, f"{ASSET_PREFIX}0", scene.frames,
                       "usdinteract scene: character body assets (SkelRoot > Skeleton + skinned Mesh)")
    with Sdf.ChangeBlock():
        for i, sk in enumerate(skeletons):
            _author_asset(layer, f"/{ASSET_PREFIX}{i}", sk)
    return layer


_BOUNDS_CHUNK = 2048  # units timeline frames skinned at once: the skinning's temporaries stay a few MB


def _timeline_bounds(tl) -> np.ndarray:
    """(F, 2, 3) body box at every frame of a units timeline, in chunks of frames (frames are independent, so
    the boxes are the same as in one go; the timeline grows with the crowd's junction blends)."""
    rot, tr = tl.arrays()
    return np.concatenate([body_bounds(tl.skeleton, rot[i:i + _BOUNDS_CHUNK], tr[i:i + _BOUNDS_CHUNK])
                           for i in range(0, max(len(rot), 1), _BOUNDS_CHUNK)])


def _character_extents(scene: Scene, plan: PlaybackPlan, reuse: bool) -> list[np.ndarray]:
    """Per character (plan order), the (2, 3) box its body fills over the scene, in its SkelRoot's space.

    Each timeline's per-frame body boxes are computed once; a character's box
    is the union over the timeline frames it shows (reused: the SkelRoot's
    transform places them) or over those frames placed on the ground (baked:
    the placement is in the animation).
    """
    boxes = [_timeline_bounds(tl) for tl in plan.timelines]
    out = []
    for cp in plan.characters:
        idx, which = cp.frame_map(scene.frames)
        frames = boxes[cp.timeline][idx]
        if reuse:
            out.append(padded(union_bounds(frames)))
        else:
            yaw = np.array([p.yaw for p in cp.pieces])[which]
            off = np.array([p.translation for p in cp.pieces], dtype=np.float64)[which]
            out.append(padded(union_bounds(frames, yaw, off)))
    return out


@dataclass
class _Placed:
    """What the layout needs of one character: prim key, scene name, body asset, extents, placement keys."""

    key: str
    name: str
    asset: int
    extent: np.ndarray
    placement: tuple[np.ndarray, np.ndarray, np.ndarray] | None   # (times, degrees, offsets); None: baked


def _placed(scene: Scene, plan: PlaybackPlan, reuse: bool, assets: Sequence[int] | None = None) -> list[_Placed]:
    """The layout's view of ``plan``'s characters (``assets``: body asset per plan timeline; None: its index)."""
    extents = _character_extents(scene, plan, reuse)
    return [_Placed(cp.key, cp.name, cp.timeline if assets is None else assets[cp.timeline], extents[i],
                    cp.placement_keys() if reuse else None) for i, cp in enumerate(plan.characters)]


def _layout_layer(root: Path, scene: Scene, placed: list[_Placed], instanceable: bool) -> Sdf.Layer:
    layer = _new_layer("usda", scene.fps, "Scene", scene.frames,
                       "usdinteract scene: characters, placement, asset references, looks")
    asset_file = f"./{scene_layer_path(root, 'character').name}"
    by_name = {c.name: c for c in scene.characters}
    with Sdf.ChangeBlock():
        define_prim(layer, SCENE, "Xform")
        looks = author_palette(layer, SCENE_LOOKS, len(placed))
        grp = define_prim(layer, CHARACTERS, "Xform")
        grp.SetInfo("kind", "group")
        for i, cp in enumerate(placed):
            spec = define_prim(layer, f"{CHARACTERS}/{cp.key}", "SkelRoot", apis=["SkelBindingAPI"])
            spec.referenceList.prependedItems = [Sdf.Reference(asset_file, Sdf.Path(f"/{ASSET_PREFIX}{cp.asset}"))]
            spec.SetInfo("kind", "component")
            if instanceable:
                spec.SetInfo("instanceable", True)
                bind_material(spec, looks[i])  # an instance's own opinions stop at its root
            else:
                bind_material(Sdf.CreatePrimInLayer(layer, f"{CHARACTERS}/{cp.key}/{BODY}"), looks[i])
            rel(spec, "skel:animationSource", [f"{ANIMATIONS}/{cp.key}"])
            attr(spec, N.CHARACTER_NAME, VT.String, cp.name, custom=True, uniform=True)
            author_extents_hint(spec, cp.extent)
            if cp.placement is not None:
                _author_placement(layer, spec, *cp.placement)
            ch = by_name[cp.name]
            vis = []
            if ch.enter > 0:
                vis += [(0.0, UsdGeom.Tokens.invisible), (float(ch.enter), UsdGeom.Tokens.inherited)]
            if ch.exit is not None and ch.exit < scene.frames - 1:
                if not vis:
                    vis.append((0.0, UsdGeom.Tokens.inherited))
                vis.append((float(ch.exit + 1), UsdGeom.Tokens.invisible))
            if vis:
                v = attr(spec, "visibility", VT.Token)
                for t, val in vis:
                    layer.SetTimeSample(v.path, t, val)
    return layer


def _author_placement(layer: Sdf.Layer, spec: Sdf.PrimSpec, times: np.ndarray, degrees: np.ndarray,
                      offsets: np.ndarray) -> None:
    """Translate + rotateY samples: each piece's placement held over the frames it owns."""
    t_spec = attr(spec, "xformOp:translate", VT.Double3)
    r_spec = attr(spec, "xformOp:rotateY", VT.Double)
    for t, off, deg in zip(times.tolist(), offsets.tolist(), degrees.tolist(), strict=True):
        layer.SetTimeSample(t_spec.path, t, Gf.Vec3d(*off))
        layer.SetTimeSample(r_spec.path, t, deg)
    attr(spec, "xformOpOrder", VT.TokenArray, Vt.TokenArray(["xformOp:translate", "xformOp:rotateY"]), uniform=True)


def _anim_spec(layer: Sdf.Layer, cp: CharacterPlayback, tokens: Vt.TokenArray) -> Sdf.PrimSpec:
    spec = define_prim(layer, f"{ANIMATIONS}/{cp.key}", "SkelAnimation")
    attr(spec, "joints", VT.TokenArray, tokens, uniform=True)
    attr(spec, N.SEGMENT_UNITS, VT.StringArray, Vt.StringArray(cp.segment_units), custom=True, uniform=True)
    attr(spec, N.SEGMENT_STARTS, VT.IntArray, Vt.IntArray(cp.segment_starts), custom=True, uniform=True)
    attr(spec, N.SEGMENT_ENDS, VT.IntArray, Vt.IntArray(cp.segment_ends), custom=True, uniform=True)
    attr(spec, N.SEGMENT_PATCHES, VT.StringArray, Vt.StringArray(cp.segment_patches), custom=True,
         uniform=True)
    return spec


def _anim_layer_reused(root: Path, scene: Scene, plan: PlaybackPlan, tile: str = "") -> Sdf.Layer:
    layer = _new_layer("usdc", scene.fps, "Scene", scene.frames,
                       "usdinteract scene: SkelAnimation per character, sequenced from shared unit clips")
    units = Sdf.AssetPathArray([Sdf.AssetPath(f"./{scene_layer_path(root, _tiled('units', tile)).name}")])
    manifest = Sdf.AssetPath(f"./{scene_layer_path(root, _tiled('units_manifest', tile)).name}")
    tokens = [Vt.TokenArray(joint_tokens(tl.skeleton)) for tl in plan.timelines]
    active = Vt.Vec2dArray.FromNumpy(np.zeros((1, 2)))
    with Sdf.ChangeBlock():
        define_prim(layer, SCENE, "Xform")
        define_prim(layer, ANIMATIONS, "Scope")
        for cp in plan.characters:
            spec = _anim_spec(layer, cp, tokens[cp.timeline])
            spec.SetInfo("clips", {"default": {
                "assetPaths": units, "primPath": f"{UNITS}/Anim_{cp.timeline}", "active": active,
                "times": Vt.Vec2dArray.FromNumpy(cp.clip_times()), "manifestAssetPath": manifest,
            }})
    return layer


def _author_samples(layer: Sdf.Layer, spec: Sdf.PrimSpec, rot: np.ndarray, tr: np.ndarray, start: int = 0) -> None:
    t_spec = attr(spec, "translations", VT.Float3Array)
    r_spec = attr(spec, "rotations", VT.QuatfArray)
    s_spec = attr(spec, "scales", VT.Half3Array)
    trans = np.ascontiguousarray(tr, dtype=np.float32)
    rots = np.ascontiguousarray(rot, dtype=np.float32)
    ones = Vt.Vec3hArray.FromNumpy(np.ones((rot.shape[1], 3), dtype=np.float16))
    tp, rp, sp = t_spec.path, r_spec.path, s_spec.path
    # One sample per frame is inherent to USD time samples; each one is a bulk numpy copy.
    for f in range(rot.shape[0]):
        t = float(start + f)
        layer.SetTimeSample(tp, t, Vt.Vec3fArray.FromNumpy(trans[f]))
        layer.SetTimeSample(rp, t, Vt.QuatfArray.FromNumpy(rots[f]))
        layer.SetTimeSample(sp, t, ones)


def _anim_layer_baked(root: Path, scene: Scene, plan: PlaybackPlan,
                      chars: list[CharacterPlayback] | None = None) -> Sdf.Layer:
    layer = _new_layer("usdc", scene.fps, "Scene", scene.frames,
                       "usdinteract scene: SkelAnimation per character, fully baked")
    tokens = [Vt.TokenArray(joint_tokens(tl.skeleton)) for tl in plan.timelines]
    arrays = [tl.arrays() for tl in plan.timelines]
    with Sdf.ChangeBlock():
        define_prim(layer, SCENE, "Xform")
        define_prim(layer, ANIMATIONS, "Scope")
        for cp in plan.characters if chars is None else chars:
            spec = _anim_spec(layer, cp, tokens[cp.timeline])
            rot, tr = bake_character(cp, plan.timelines[cp.timeline], scene.frames, arrays[cp.timeline])
            _author_samples(layer, spec, rot, tr)
    return layer


def _units_layers(root: Path, scene: Scene, plan: PlaybackPlan) -> tuple[Sdf.Layer, Sdf.Layer]:
    end = max(tl.length for tl in plan.timelines) - 1
    layer = _new_layer("usdc", scene.fps, "Units", end + 1,
                       "usdinteract scene: each used unit's motion once, normalized (value clip asset)")
    manifest = _new_layer("usda", scene.fps, "Units", end + 1, "usdinteract scene: value clip manifest")
    with Sdf.ChangeBlock():
        define_prim(layer, UNITS, "Scope")
        define_prim(manifest, UNITS, "Scope")
        for i, tl in enumerate(plan.timelines):
            path = f"{UNITS}/Anim_{i}"
            spec = define_prim(layer, path, "SkelAnimation")
            attr(spec, "joints", VT.TokenArray, Vt.TokenArray(joint_tokens(tl.skeleton)), uniform=True)
            rot, tr = tl.arrays()
            _author_samples(layer, spec, rot, tr)
            attr(spec, N.SOURCE_NAMES, VT.StringArray, Vt.StringArray([r.name for r in tl.runs]),
                 custom=True, uniform=True)
            attr(spec, N.SOURCE_OFFSETS, VT.IntArray, Vt.IntArray([r.offset for r in tl.runs]),
                 custom=True, uniform=True)
            attr(spec, N.SOURCE_LENGTHS, VT.IntArray, Vt.IntArray([r.num_frames for r in tl.runs]),
                 custom=True, uniform=True)
            m = define_prim(manifest, path, "SkelAnimation")
            attr(m, "translations", VT.Float3Array)
            attr(m, "rotations", VT.QuatfArray)
            attr(m, "scales", VT.Half3Array)
    return layer, manifest


def _library_patch_prims(library_file: Path) -> dict[str, str]:
    """Patch name -> prim name under /Library/Patches, read from the patches layer (Sdf only, no composition)."""
    from .library_io import layer_path

    out: dict[str, str] = {}
    layer = Sdf.Layer.FindOrOpen(str(layer_path(library_file, "patches")))
    spec = layer.GetPrimAtPath(N.PATCHES) if layer else None
    if spec is None:
        return out
    for child in spec.nameChildren:
        a = child.attributes.get(N.NAME)
        out[str(a.default) if a is not None and a.default else child.name] = child.name
    return out


def _events_layer(root: Path, scene: Scene, keys: dict[str, str], library_file: Path | None) -> Sdf.Layer:
    layer = _new_layer("usda", scene.fps, "Scene", scene.frames, "usdinteract scene: interaction events")
    char_prim = {name: f"{CHARACTERS}/{key}" for name, key in keys.items()}
    patch_prims = _library_patch_prims(library_file) if library_file is not None else {}
    with Sdf.ChangeBlock():
        define_prim(layer, SCENE, "Xform")
        if library_file is not None:
            lib = Sdf.CreatePrimInLayer(layer, LIBRARY_REF)
            lib.specifier = Sdf.SpecifierClass
            lib.referenceList.prependedItems = [
                Sdf.Reference(relative_asset_path(library_file, root.parent), Sdf.Path(N.LIBRARY))]
        define_prim(layer, EVENTS, "Scope")
        names = unique_names([f"Event_{i:04d}_{e.patch}" for i, e in enumerate(scene.events)])
        for e, n in zip(scene.events, names, strict=True):
            spec = define_prim(layer, f"{EVENTS}/{n}", S.INTERACTION_EVENT)
            if library_file is not None:
                pname = patch_prims.get(e.patch)
                if pname is None:
                    raise UsdInteractError(f"event uses patch {e.patch!r}, not in the library", where=library_file)
                rel(spec, N.EVENT_PATCH, [f"{LIBRARY_REF}/Patches/{pname}"])
            try:
                rel(spec, N.EVENT_CHARACTERS, [char_prim[c] for c in e.characters])
            except KeyError as err:
                raise UsdInteractError(f"event {e.patch!r} names unknown character {err.args[0]!r}") from None
            attr(spec, N.START_TIME, VT.Double, float(e.start))
            attr(spec, N.END_TIME, VT.Double, float(e.end))
            attr(spec, N.PATCH_NAME, VT.String, e.patch, custom=True, uniform=True)
            attr(spec, N.JOIN, VT.Token, e.join, custom=True, uniform=True)
        _author_presence(layer, scene, char_prim)
    return layer


def _author_presence(layer: Sdf.Layer, scene: Scene, char_prim: dict[str, str]) -> None:
    # when a character walks in, leaves, is knocked out for good: over its prim, in the events layer
    for ch in scene.characters:
        times = [(N.ENTRY_TIME, ch.enter if ch.enter > 0 else None), (N.EXIT_TIME, ch.exit),
                 (N.ELIMINATED_TIME, ch.eliminated)]
        times = [(name, t) for name, t in times if t is not None]
        if times:
            spec = Sdf.CreatePrimInLayer(layer, char_prim[ch.name])
            for name, t in times:
                attr(spec, name, VT.Double, float(t), custom=True, uniform=True)


def _build(root: Path, scene: Scene, plan: PlaybackPlan, reuse: bool, library_file: Path | None,
           instanceable: bool = False) -> dict[str, Sdf.Layer]:
    keys = {c.name: c.key for c in plan.characters}
    layers = {"root": _root_layer(root, scene), "character": _character_layer(root, scene, _skeletons(plan)),
              "layout": _layout_layer(root, scene, _placed(scene, plan, reuse), instanceable),
              "events": _events_layer(root, scene, keys, library_file)}
    if reuse:
        layers["anim"] = _anim_layer_reused(root, scene, plan)
        layers["units"], layers["units_manifest"] = _units_layers(root, scene, plan)
    else:
        layers["anim"] = _anim_layer_baked(root, scene, plan)
    return layers


def _target(root: Path, kind: str) -> Path:
    return root if kind == "root" else scene_layer_path(root, kind)


def _export_sizes(layers: dict[str, Sdf.Layer], root: Path, folder: Path) -> dict[str, int]:
    sizes = {}
    for kind, layer in layers.items():
        p = folder / _target(root, kind).name
        save_layer_as(layer, p)
        sizes[kind] = p.stat().st_size
    return sizes


def _other_form_bytes(root: Path, scene: Scene, plan: PlaybackPlan, reuse_written: bool, library_file: Path | None,
                      baked_size: str, instanceable: bool) -> tuple[int, str]:
    """Bytes of the form not written (to a temp dir), and how they were obtained."""
    with tempfile.TemporaryDirectory(prefix=".usdinteract-size-", dir=root.parent) as d:
        folder = Path(d)
        if not reuse_written:
            layers = _build(root, scene, plan, True, library_file, instanceable)
            return sum(_export_sizes(layers, root, folder).values()), "written"
        n = len(plan.characters)
        mode = baked_size
        if mode == "auto":
            mode = "write" if n * scene.frames <= _BAKED_AUTO_LIMIT else "extrapolate"
        if mode == "write":
            layers = _build(root, scene, plan, False, library_file, instanceable)
            return sum(_export_sizes(layers, root, folder).values()), "written"
        k = max(1, min(n, _BAKED_AUTO_LIMIT // max(scene.frames, 1)))
        layers = {"root": _root_layer(root, scene), "character": _character_layer(root, scene, _skeletons(plan)),
                  "layout": _layout_layer(root, scene, _placed(scene, plan, False), instanceable),
                  "events": _events_layer(root, scene, {c.name: c.key for c in plan.characters}, library_file)}
        fixed = sum(_export_sizes(layers, root, folder).values())
        empty = _export_sizes({"anim": _anim_layer_baked(root, scene, plan, chars=[])}, root, folder)["anim"]
        part = _export_sizes({"anim": _anim_layer_baked(root, scene, plan, chars=plan.characters[:k])}, root,
                             folder)["anim"]
        anim = empty + (part - empty) * n / k
        return int(round(fixed + anim)), f"extrapolated from {k} characters"


# --- tiled scenes: one animation layer per tile, written in parallel -------------------
@dataclass
class _TileTask:
    """One tile's share of the write: its characters (a scene of them), prim keys, where its layers go."""

    root: Path
    tile: str
    scene: Scene
    keys: list[str]
    reuse: bool
    blend_frames: int
    blend_tolerance: float
    out: dict[str, Path]
    plant_feet: bool = True


@dataclass
class _TileWritten:
    """What the whole-scene layers need back from a tile: skeletons, its characters' layout, counts."""

    skeletons: list[Skeleton]
    placed: list[_Placed]
    units: set[str]
    segments: int
    blends: int
    jump: float
    jump_blended: float
    seconds: float
    plan_seconds: float


def _write_tile(task: _TileTask, library: MotionLibrary) -> _TileWritten:
    """Plan a tile's playback and save its animation layers (and its clip asset) where ``task.out`` says."""
    t0 = time.process_time()
    plan = plan_playback(task.scene, library, task.blend_frames, task.blend_tolerance, keys=task.keys,
                         plant_feet=task.plant_feet)
    planned = time.process_time() - t0
    anim = _tiled("anim", task.tile)
    if task.reuse:
        layers = {anim: _anim_layer_reused(task.root, task.scene, plan, task.tile)}
        layers[_tiled("units", task.tile)], layers[_tiled("units_manifest", task.tile)] = \
            _units_layers(task.root, task.scene, plan)
    else:
        layers = {anim: _anim_layer_baked(task.root, task.scene, plan)}
    for kind, layer in layers.items():
        save_layer_as(layer, task.out[kind.removesuffix(f"_{task.tile}")])
    del layers
    units = {r.name for tl in plan.timelines for r in tl.runs if not r.blend}
    placed = _placed(task.scene, plan, task.reuse)
    return _TileWritten(_skeletons(plan), placed, units, plan.segment_count, plan.blend_count, plan.max_jump(),
                        plan.max_jump(blended=True), time.process_time() - t0, planned)


def _scene_tiles(scene: Scene) -> list[tuple[str, list[str]]] | None:
    """(tile name, its characters' names) of a scene composed in tiles (compose.tiles), None for one tile."""
    tiles = scene.meta.get("tiles") if isinstance(scene.meta, dict) else None
    if not tiles or len(tiles) < 2:
        return None
    return [(str(t["name"]), list(t["characters"])) for t in tiles]


def _stale_tile_layers(root: Path, keep: Iterable[Path]) -> list[Path]:
    """Tile layers beside ``root`` from an earlier write that ``keep`` (this write's layers) does not hold."""
    keep = {p.name for p in keep}
    pattern = re.compile(re.escape(root.stem) + r"_(anim|units|units_manifest)_t\d+\.(usdc|usda)")
    return sorted(p for p in root.parent.iterdir() if pattern.fullmatch(p.name) and p.name not in keep)


def _write_tiled(root: Path, scene: Scene, library: MotionLibrary, tiles: list[tuple[str, list[str]]],
                 reuse: bool, lib_file: Path | None, blend_frames: int, blend_tolerance: float, instanceable: bool,
                 workers: int | None, scheduler: str | None, progress: bool,
                 t_start: float, plant_feet: bool = True) -> SceneWriteReport:
    names = [c.name for c in scene.characters]
    key_of = dict(zip(names, unique_names(names), strict=True))
    by_name = {c.name: c for c in scene.characters}
    tiles = [(t, who) for t, who in tiles if who]
    kinds = ["anim", "units", "units_manifest"] if reuse else ["anim"]
    targets = {kind: _target(root, kind) for kind in ("root", "character", "layout", "events")}
    targets.update({_tiled(k, t): scene_layer_path(root, _tiled(k, t)) for t, _ in tiles for k in kinds})
    with atomic_dir_outputs(list(targets.values())) as tmp:
        tasks = [_TileTask(root, t, Scene(scene.fps, scene.frames, [by_name[n] for n in who], [], scene.arena,
                                          scene.seed, scene.library), [key_of[n] for n in who], reuse, blend_frames,
                           blend_tolerance, {k: tmp[targets[_tiled(k, t)]] for k in kinds}, plant_feet)
                 for t, who in tiles]
        # pxr's thread pool does not survive a fork: the write's workers start from a clean process
        done = run_tasks(_write_tile, tasks, library, workers=workers, scheduler=scheduler, progress=progress,
                         desc="write tiles", unit="tile", what="the scene", start_method="forkserver")
        skeletons: list[Skeleton] = []
        asset_of: dict[tuple, int] = {}
        placed: list[_Placed] = []
        for w in done:
            local = []
            for sk in w.skeletons:
                local.append(asset_of.setdefault(skeleton_key(sk), len(skeletons)))
                if local[-1] == len(skeletons):
                    skeletons.append(sk)
            for p in w.placed:
                p.asset = local[p.asset]
                placed.append(p)
        sublayers = ["events", "layout", *(_tiled("anim", t) for t, _ in tiles)]
        layers = {"root": _root_layer(root, scene, sublayers), "character": _character_layer(root, scene, skeletons),
                  "layout": _layout_layer(root, scene, placed, instanceable),
                  "events": _events_layer(root, scene, key_of, lib_file)}
        for kind, layer in layers.items():
            save_layer_as(layer, tmp[targets[kind]])
        del layers
    # an earlier write's layers that this one does not list: single-tile animation, other tiles
    for stale in [scene_layer_path(root, k) for k in TILE_KINDS] + _stale_tile_layers(root, targets.values()):
        if stale.exists():
            os.remove(stale)
    sizes = {kind: p.stat().st_size for kind, p in targets.items()}
    units = set().union(*(w.units for w in done))
    return SceneWriteReport(
        root=root, layers=targets, reuse=reuse, characters=len(placed), frames=int(scene.frames),
        segments=sum(w.segments for w in done), units=len(units), blends=sum(w.blends for w in done),
        events=len(scene.events), bytes_reused=sum(sizes.values()) if reuse else None,
        bytes_baked=None if reuse else sum(sizes.values()), baked_size_method=None if reuse else "written",
        max_junction_jump=max(w.jump for w in done), max_junction_jump_blended=max(w.jump_blended for w in done),
        seconds=time.perf_counter() - t_start, layer_bytes=sizes, instanceable=instanceable,
        tile_seconds={t: w.seconds for (t, _), w in zip(tiles, done, strict=True)},
        tile_plan_seconds={t: w.plan_seconds for (t, _), w in zip(tiles, done, strict=True)},
    )


def write_scene(
    scene: Scene,
    library: MotionLibrary,
    path: str | Path,
    *,
    reuse: bool = True,
    library_path: str | Path | None = None,
    blend_frames: int = 6,
    blend_tolerance: float = 0.01,
    baked_size: str = "auto",
    measure_other_form: bool = False,
    instanceable: bool = False,
    workers: int | None = 1,
    scheduler: str | None = None,
    progress: bool = False,
    plant_feet: bool = True,
) -> SceneWriteReport:
    """Write ``scene`` as a layered USD stage rooted at ``path`` (``SCENE.usda``), atomically.

    ``library_path`` (default ``scene.library`` when that file exists) is the
    library stage whose patches the events target. ``measure_other_form``
    also builds the form not written (in a temp dir) to report its size;
    ``baked_size`` is then "auto", "write" or "extrapolate" (how the baked
    form's size is measured when writing the reused form). ``instanceable``
    marks the characters instanceable (see the module notes: lighter in Hydra,
    static in Blender). Same inputs give byte-identical layers.

    A scene composed in tiles (``scene.meta["tiles"]``, see
    :mod:`usdinteract.compose.tiles`) is written with each tile's animation
    in its own layer, ``SCENE_anim_t00.usdc``... (and, reused, its own clip
    asset ``SCENE_units_t00.usdc``), sublayered by the root after the events
    and layout, so muting one freezes that region and a viewer loads only the
    tiles it shows. ``workers`` processes (None: the machine's cores) or the
    Dask ``scheduler`` (whose workers see the output folder) plan and write
    the tiles' layers; the bytes are the same whichever does.
    ``plant_feet`` (default) keeps feet planted in the source fixed through
    junction blends and placement changes (:func:`plan_playback`); False
    plays the units' legs as they are: smaller clip files, more foot skating.
    ``measure_other_form`` is not done for a tiled scene. One-tile scenes keep
    the whole-scene layout.
    """
    t_start = time.perf_counter()
    root = Path(path)
    if root.suffix != ".usda":
        raise UsdInteractError("the scene root layer must be a .usda file", where=root)
    if baked_size not in ("auto", "write", "extrapolate"):
        raise UsdInteractError(f"unknown baked_size {baked_size!r}", where=root)
    if abs(float(scene.fps) - float(library.fps)) > 1e-6:
        raise UsdInteractError(f"scene is at {scene.fps} fps, library at {library.fps}", where=root)
    if scene.frames < 1:
        raise UsdInteractError("scene has no frames", where=root)
    root.parent.mkdir(parents=True, exist_ok=True)
    lib_file = library_path if library_path is not None else (scene.library or None)
    if lib_file is not None:
        lib_file = Path(lib_file)
        if not lib_file.is_file():
            if library_path is not None:
                raise UsdInteractError("no such library stage", where=lib_file)
            lib_file = None
    tiles = _scene_tiles(scene)
    if tiles is not None:
        return _write_tiled(root, scene, library, tiles, reuse, lib_file, blend_frames, blend_tolerance,
                            instanceable, workers, scheduler, progress, t_start, plant_feet)
    plan = plan_playback(scene, library, blend_frames, blend_tolerance,
                         keys=unique_names([c.name for c in scene.characters]), plant_feet=plant_feet)
    layers = _build(root, scene, plan, reuse, lib_file, instanceable)
    targets = {kind: _target(root, kind) for kind in layers}
    with atomic_dir_outputs(list(targets.values())) as tmp:
        for kind, layer in layers.items():
            save_layer_as(layer, tmp[targets[kind]])
    if not reuse:
        for kind in ("units", "units_manifest"):  # a previous reused write's clip assets are stale now
            stale = scene_layer_path(root, kind)
            if stale.exists():
                os.remove(stale)
    for stale in _stale_tile_layers(root, targets.values()):   # a tiled write's, before this one
        os.remove(stale)
    sizes = {kind: p.stat().st_size for kind, p in targets.items()}
    del layers  # saved: free them before the other form is built for its size
    t_written = time.perf_counter() - t_start
    other, method = None, None
    if measure_other_form:
        other, method = _other_form_bytes(root, scene, plan, reuse, lib_file, baked_size, instanceable)
    written = sum(sizes.values())
    return SceneWriteReport(
        root=root, layers=targets, reuse=reuse, characters=len(plan.characters), frames=int(scene.frames),
        segments=plan.segment_count, units=plan.unit_count, blends=plan.blend_count, events=len(scene.events),
        bytes_reused=written if reuse else other, bytes_baked=other if reuse else written,
        baked_size_method=method if reuse else "written",
        max_junction_jump=plan.max_jump(), max_junction_jump_blended=plan.max_jump(blended=True),
        seconds=t_written, seconds_other_form=time.perf_counter() - t_start - t_written, layer_bytes=sizes,
        instanceable=instanceable,
    )


# --- reading (tests, tools) --------------------------------------------------------
def read_scene_characters(path: str | Path, frames: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Character name -> joint world positions (F, J, 3) over the stage's frames, through UsdSkel only."""
    where = str(path)
    if not Path(path).is_file():
        raise UsdInteractError("no such file", where=where)
    stage = Usd.Stage.Open(where)
    if stage is None:
        raise UsdInteractError("cannot open stage", where=where)
    if frames is None:
        frames = np.arange(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)
    chars = stage.GetPrimAtPath(CHARACTERS)
    if not chars:
        raise UsdInteractError(f"no {CHARACTERS} prim", where=where)
    pred = Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)
    cache = UsdSkel.Cache()
    xf = UsdGeom.XformCache()
    out: dict[str, np.ndarray] = {}
    for prim in chars.GetChildren():
        if not prim.IsA(UsdSkel.Root):
            continue
        cache.Populate(UsdSkel.Root(prim), pred)
        skels = [p for p in Usd.PrimRange(prim, pred) if p.IsA(UsdSkel.Skeleton)]
        if not skels:
            raise UsdInteractError("SkelRoot without a Skeleton", where=where, prim=str(prim.GetPath()))
        q = cache.GetSkelQuery(UsdSkel.Skeleton(skels[0]))
        if not q or not q.GetAnimQuery():
            raise UsdInteractError("Skeleton has no bound animation", where=where, prim=str(skels[0].GetPath()))
        name_attr = prim.GetAttribute(N.CHARACTER_NAME)
        name = str(name_attr.Get()) if name_attr and name_attr.HasAuthoredValue() else prim.GetName()
        pos = np.empty((len(frames), len(q.GetJointOrder()), 3))
        for i, t in enumerate(frames):
            tc = Usd.TimeCode(float(t))
            xf.SetTime(tc)
            # The query of an instanced skeleton belongs to the prototype: take the placement from
            # the instance proxy, not q.ComputeJointWorldTransforms (which would drop the instance's xform).
            l2w = np.asarray(xf.GetLocalToWorldTransform(skels[0]))
            m = np.asarray(q.ComputeJointSkelTransforms(tc)) @ l2w
            pos[i] = m[:, 3, :3]
        out[name] = pos * UsdGeom.GetStageMetersPerUnit(stage)
    return out


def _visible_range(prim: Usd.Prim, frames: int) -> tuple[int, int | None]:
    """(enter, exit) of a character from the visibility samples the layout writes (exit None: to the end)."""
    vis = prim.GetAttribute("visibility")
    enter, leave = 0, None
    for t in (vis.GetTimeSamples() if vis else []):
        if vis.Get(t) == UsdGeom.Tokens.inherited:
            enter = int(round(t)) if leave is None else enter
        elif t > 0:
            leave = int(round(t)) - 1
    return enter, (leave if leave is not None and leave < frames - 1 else None)


def read_scene_timeline(path: str | Path) -> Scene:
    """The scene's characters (name, enter, exit, elimination; no segments) and events, as written in its layers."""
    where = str(path)
    stage = Usd.Stage.Open(where) if Path(path).is_file() else None
    if stage is None or not stage.GetPrimAtPath(CHARACTERS):
        raise UsdInteractError(f"not a scene stage (no {CHARACTERS})", where=where)
    t0, t1 = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    frames = int(round(t1 - t0)) + 1
    chars, name_of = [], {}
    for prim in stage.GetPrimAtPath(CHARACTERS).GetChildren():
        name_attr = prim.GetAttribute(N.CHARACTER_NAME)
        name = str(name_attr.Get()) if name_attr and name_attr.HasAuthoredValue() else prim.GetName()
        name_of[prim.GetPath()] = name
        enter, leave = _visible_range(prim, frames)
        down = prim.GetAttribute(N.ELIMINATED_TIME)
        down = int(round(down.Get() - t0)) if down and down.HasAuthoredValue() else None
        chars.append(SceneCharacter(name, [], enter=enter, exit=leave, eliminated=down))
    events = []
    ev_root = stage.GetPrimAtPath(EVENTS)
    for e in (ev_root.GetChildren() if ev_root else []):
        who = tuple(name_of.get(t, t.name) for t in e.GetRelationship(N.EVENT_CHARACTERS).GetTargets())
        join = e.GetAttribute(N.JOIN)
        events.append(SceneEvent(str(e.GetAttribute(N.PATCH_NAME).Get()), who,
                                 int(round(e.GetAttribute(N.START_TIME).Get() - t0)),
                                 int(round(e.GetAttribute(N.END_TIME).Get() - t0)),
                                 str(join.Get()) if join and join.HasAuthoredValue() else "new"))
    return Scene(stage.GetTimeCodesPerSecond(), frames, chars, events)


def layer_files(root: str | Path) -> list[Path]:
    """The scene's layer files that exist on disk, root first (a tiled scene's tile layers after the others)."""
    root = Path(root)
    whole = [p for k in LAYER_KINDS if (p := scene_layer_path(root, k)).exists()]
    return [root] + whole + (_stale_tile_layers(root, []) if root.parent.is_dir() else [])


__all__ = ["TILE_KINDS", "SceneWriteReport", "layer_files", "read_scene_characters", "read_scene_timeline",
           "scene_layer_path", "tile_layer_paths", "write_scene"]
