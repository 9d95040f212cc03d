"""The scene stage's layers (see :mod:`usdinteract.usd.scene_io` for the layout): their file names, the
Sdf builders of each (root, body assets, layout, events, animation, the units clip asset), and the report of
a write. Authoring only: the caller plans the playback and saves the layers.
"""

from __future__ import annotations

import re
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from itertools import repeat
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, UsdGeom, Vt

from ..compose.body import SkinnedBounds, body_mesh, segment_unions
from ..compose.playback import CharacterPlayback, PlaybackPlan, bake_character
from ..compose.scene import Scene
from ..errors import UsdInteractError
from ..motion.clip import yaw_rotation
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
    set_layer_metadata,
    unique_names,
)

VT = Sdf.ValueTypeNames

LAYER_KINDS = {"events": "usda", "layout": "usda", "anim": "usdc", "character": "usda",
               "units": "usdc", "units_manifest": "usda"}
_SUBLAYERS = ("events", "layout", "anim")  # strongest first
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


_BOUNDS_CHUNK = 4096  # units timeline frames skinned at once: the skinning's temporaries stay tens of MB


def _timeline_bounds(tl, arrays: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(F, 2, 3) body box at every frame of a units timeline, in chunks of frames (frames are independent, so
    the boxes are the same as in one go; the timeline grows with the crowd's junction blends and planted feet),
    the body prepared once (:func:`usdinteract.usd.bodies.body_bounds`'s mesh)."""
    rot, tr = tl.arrays() if arrays is None else arrays
    pts, _, _, joints = body_mesh(tl.skeleton)
    bounds = SkinnedBounds(tl.skeleton, pts, joints)
    return np.concatenate([bounds(rot[i:i + _BOUNDS_CHUNK], tr[i:i + _BOUNDS_CHUNK])
                           for i in range(0, max(len(rot), 1), _BOUNDS_CHUNK)])


def _character_extents(scene: Scene, plan: PlaybackPlan, reuse: bool, arrays: list | None = None) -> list[np.ndarray]:
    """Per character (plan order), the (2, 3) box its body fills over the scene, in its SkelRoot's space.

    Each timeline's per-frame body boxes are computed once; a character's box
    is the union over the timeline frames it shows (reused: the SkelRoot's
    transform places them) or over those frames placed on the ground (baked:
    the placement is in the animation), every character's in one pass
    (:func:`usdinteract.compose.body.segment_unions`, one segment each).
    """
    boxes = [_timeline_bounds(tl, None if arrays is None else arrays[i]) for i, tl in enumerate(plan.timelines)]
    if not plan.characters:
        return []
    frames, pieces, yaws, offsets = [], [], [], []
    first = 0   # the character's first piece among all characters' pieces
    for cp in plan.characters:
        idx, which = cp.frame_map(scene.frames)
        # a held frame shows the same box placed the same way: once is enough for the union
        new = np.ones(len(idx), dtype=bool)
        np.not_equal(idx[1:], idx[:-1], out=new[1:])
        new[1:] |= which[1:] != which[:-1]
        frames.append(boxes[cp.timeline][idx[new]])
        if not reuse:
            pieces.append(which[new] + first)
            first += len(cp.pieces)
            yaws.extend(p.yaw for p in cp.pieces)
            offsets.extend(p.translation for p in cp.pieces)
    starts = np.concatenate([[0], np.cumsum([len(f) for f in frames[:-1]])])
    if reuse:
        unions = segment_unions(np.concatenate(frames), starts)
    else:
        piece = np.concatenate(pieces)
        turns = yaw_rotation(np.array(yaws, dtype=np.float64)).as_matrix()   # (pieces, 3, 3), row by row
        unions = segment_unions(np.concatenate(frames), starts, turns[piece],
                                np.array(offsets, dtype=np.float64)[piece])
    return list(padded(unions))


@dataclass
class PlacedCharacter:
    """What the layout needs of one character: prim key, scene name, body asset, extents, placement keys."""

    key: str
    name: str
    asset: int
    extent: np.ndarray
    placement: tuple[np.ndarray, np.ndarray, np.ndarray] | None   # (times, degrees, offsets); None: baked
    scale: float = 1.0   # the body's size (CharacterPlayback.scale): its root's uniform scale


def _placed(scene: Scene, plan: PlaybackPlan, reuse: bool, assets: Sequence[int] | None = None,
            arrays: list | None = None) -> list[PlacedCharacter]:
    """The layout's view of ``plan``'s characters (``assets``: body asset per plan timeline; None: its index)."""
    extents = _character_extents(scene, plan, reuse, arrays)
    return [PlacedCharacter(cp.key, cp.name, cp.timeline if assets is None else assets[cp.timeline], extents[i],
                    cp.placement_keys() if reuse else None, cp.scale) for i, cp in enumerate(plan.characters)]


def _layout_layer(root: Path, scene: Scene, placed: list[PlacedCharacter], instanceable: bool) -> Sdf.Layer:
    layout = LayoutDraft(root, scene, [(cp.key, cp.name) for cp in placed], instanceable)
    return layout.finish(placed)


class LayoutDraft:
    """The layout layer in two steps: what the scene alone says of each character (its prim, look, animation
    source, name, visibility) first, while its tiles are written; then, with the tiles' results, what the
    playback says (body asset, extents, placement). The same layer as authored in one go (the usda writer
    orders properties and metadata itself; the characters' prims are created in ``order``)."""

    def __init__(self, root: Path, scene: Scene, order: Sequence[tuple[str, str]], instanceable: bool) -> None:
        self.order = list(order)   # (prim key, scene name) of each character, in the layout's order
        self.asset_file = f"./{scene_layer_path(root, 'character').name}"
        self.layer = layer = _new_layer("usda", scene.fps, "Scene", scene.frames,
                                        "usdinteract scene: characters, placement, asset references, looks")
        by_name = {c.name: c for c in scene.characters}
        self.specs: list[Sdf.PrimSpec] = []
        with Sdf.ChangeBlock():
            define_prim(layer, SCENE, "Xform")
            looks = author_palette(layer, SCENE_LOOKS, len(self.order))
            grp = define_prim(layer, CHARACTERS, "Xform")
            grp.SetInfo("kind", "group")
            for i, (key, name) in enumerate(self.order):
                spec = define_prim(layer, f"{CHARACTERS}/{key}", "SkelRoot", apis=["SkelBindingAPI"])
                spec.SetInfo("kind", "component")
                if instanceable:
                    spec.SetInfo("instanceable", True)
                    bind_material(spec, looks[i])  # an instance's own opinions stop at its root
                else:
                    bind_material(Sdf.CreatePrimInLayer(layer, f"{CHARACTERS}/{key}/{BODY}"), looks[i])
                rel(spec, "skel:animationSource", [f"{ANIMATIONS}/{key}"])
                attr(spec, N.CHARACTER_NAME, VT.String, name, custom=True, uniform=True)
                ch = by_name[name]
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
                self.specs.append(spec)

    def finish(self, placed: list[PlacedCharacter]) -> Sdf.Layer:
        """The layer, each character's playback authored from ``placed`` (in the draft's order)."""
        if [(cp.key, cp.name) for cp in placed] != self.order:
            raise ValueError("the layout's characters are not the draft's, in its order")
        layer = self.layer
        with Sdf.ChangeBlock():
            for spec, cp in zip(self.specs, placed, strict=True):
                spec.referenceList.prependedItems = [Sdf.Reference(self.asset_file,
                                                                   Sdf.Path(f"/{ASSET_PREFIX}{cp.asset}"))]
                author_extents_hint(spec, cp.extent)   # GeomModelAPI after the draft's API schemas, as in one go
                if cp.placement is not None:
                    author_placement(layer, spec, *cp.placement, scale=cp.scale)
                elif cp.scale != 1.0:
                    attr(spec, "xformOp:scale", VT.Double3, Gf.Vec3d(cp.scale, cp.scale, cp.scale))
                    attr(spec, "xformOpOrder", VT.TokenArray, Vt.TokenArray(["xformOp:scale"]), uniform=True)
        return layer


def author_placement(layer: Sdf.Layer, spec: Sdf.PrimSpec, times: np.ndarray, degrees: np.ndarray,
                      offsets: np.ndarray, scale: float = 1.0, then: Sequence[str] = ()) -> None:
    """Translate + rotateY samples: each piece's placement held over the frames it owns; a body of another
    size (``scale``) also gets a uniform scale applied first, its own-space offsets scaled to the scene's;
    ``then``: ops the caller authors, applied before all these (after them in the op order)."""
    t_spec = attr(spec, "xformOp:translate", VT.Double3)
    r_spec = attr(spec, "xformOp:rotateY", VT.Double)
    offsets = np.asarray(offsets, dtype=np.float64) * scale if scale != 1.0 else offsets
    times, degrees = times.tolist(), degrees.tolist()
    n = len(times)
    if len(degrees) != n or len(offsets) != n:
        raise ValueError(f"{n} placement times for {len(degrees)} angles and {len(offsets)} offsets")
    # each attribute's samples in a row, the offsets' Gf.Vec3d out of one Vt array: half the Python calls
    offsets = Vt.Vec3dArray.FromNumpy(np.ascontiguousarray(offsets, dtype=np.float64).reshape(n, 3))
    deque(map(layer.SetTimeSample, repeat(t_spec.path, n), times, offsets), maxlen=0)
    deque(map(layer.SetTimeSample, repeat(r_spec.path, n), times, degrees), maxlen=0)
    ops = ["xformOp:translate", "xformOp:rotateY"]
    if scale != 1.0:
        attr(spec, "xformOp:scale", VT.Double3, Gf.Vec3d(scale, scale, scale))
        ops.append("xformOp:scale")
    attr(spec, "xformOpOrder", VT.TokenArray, Vt.TokenArray([*ops, *then]), uniform=True)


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
    scales = [_identity_scales(len(tl.skeleton.joint_names)) for tl in plan.timelines]
    active = Vt.Vec2dArray.FromNumpy(np.zeros((1, 2)))
    with Sdf.ChangeBlock():
        define_prim(layer, SCENE, "Xform")
        define_prim(layer, ANIMATIONS, "Scope")
        for cp in plan.characters:
            spec = _anim_spec(layer, cp, tokens[cp.timeline])
            attr(spec, "scales", VT.Half3Array, scales[cp.timeline])   # constant: not sequenced by the clips
            spec.SetInfo("clips", {"default": {
                "assetPaths": units, "primPath": f"{UNITS}/Anim_{cp.timeline}", "active": active,
                "times": Vt.Vec2dArray.FromNumpy(cp.clip_times()), "manifestAssetPath": manifest,
            }})
    return layer


def _identity_scales(joints: int) -> Vt.Vec3hArray:
    """The joints' scales: always ones (a body of another size is scaled at its SkelRoot)."""
    return Vt.Vec3hArray.FromNumpy(np.ones((joints, 3), dtype=np.float16))


def _float_rows(a: np.ndarray) -> np.ndarray:
    """``a`` (F, ...) as C-contiguous flat rows (F, n) of floats or doubles (as it is when it has them): what Vt
    reads per frame, the same values as a row of any shape, a tenth faster flat (one index to step, not two)."""
    a = np.asarray(a)
    a = np.ascontiguousarray(a, dtype=a.dtype if a.dtype in (np.float32, np.float64) else np.float32)
    return a.reshape(a.shape[0], int(np.prod(a.shape[1:], dtype=np.int64)))


def _author_samples(layer: Sdf.Layer, spec: Sdf.PrimSpec, rot: np.ndarray, tr: np.ndarray, start: int = 0) -> None:
    """Translations and rotations, one time sample per frame (scales are constant: the caller authors them
    once, as a default value)."""
    t_spec = attr(spec, "translations", VT.Float3Array)
    r_spec = attr(spec, "rotations", VT.QuatfArray)
    # doubles as they are: Vt rounds each to a float as numpy's astype does (the same bits), without a float
    # copy of every frame
    trans, rots = _float_rows(tr), _float_rows(rot)
    n = rot.shape[0]
    times = np.arange(start, start + n, dtype=np.float64).tolist()
    # One sample per frame is inherent to USD time samples; each one is a bulk numpy copy, and the loops over
    # frames run in map (an attribute's samples in a row: the same layer as frame by frame, a sixth cheaper)
    for path, values in ((t_spec.path, map(Vt.Vec3fArray.FromNumpy, trans)),
                         (r_spec.path, map(Vt.QuatfArray.FromNumpy, rots))):
        deque(map(layer.SetTimeSample, repeat(path, n), times, values), maxlen=0)


def _anim_layer_baked(root: Path, scene: Scene, plan: PlaybackPlan,
                      chars: list[CharacterPlayback] | None = None, arrays: list | None = None) -> Sdf.Layer:
    layer = _new_layer("usdc", scene.fps, "Scene", scene.frames,
                       "usdinteract scene: SkelAnimation per character, fully baked")
    tokens = [Vt.TokenArray(joint_tokens(tl.skeleton)) for tl in plan.timelines]
    scales = [_identity_scales(len(tl.skeleton.joint_names)) for tl in plan.timelines]
    arrays = [tl.arrays() for tl in plan.timelines] if arrays is None else arrays
    with Sdf.ChangeBlock():
        define_prim(layer, SCENE, "Xform")
        define_prim(layer, ANIMATIONS, "Scope")
        for cp in plan.characters if chars is None else chars:
            spec = _anim_spec(layer, cp, tokens[cp.timeline])
            rot, tr = bake_character(cp, plan.timelines[cp.timeline], scene.frames, arrays[cp.timeline])
            _author_samples(layer, spec, rot, tr)
            attr(spec, "scales", VT.Half3Array, scales[cp.timeline])
    return layer


def _units_layers(root: Path, scene: Scene, plan: PlaybackPlan, arrays: list | None = None
                  ) -> tuple[Sdf.Layer, Sdf.Layer]:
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
            rot, tr = tl.arrays() if arrays is None else arrays[i]
            _author_samples(layer, spec, rot, tr)
            attr(spec, N.SOURCE_NAMES, VT.StringArray, Vt.StringArray([r.name for r in tl.runs]),
                 custom=True, uniform=True)
            attr(spec, N.SOURCE_OFFSETS, VT.IntArray, Vt.IntArray([r.offset for r in tl.runs]),
                 custom=True, uniform=True)
            attr(spec, N.SOURCE_LENGTHS, VT.IntArray, Vt.IntArray([r.num_frames for r in tl.runs]),
                 custom=True, uniform=True)
            m = define_prim(manifest, path, "SkelAnimation")
            attr(m, "translations", VT.Float3Array)
            attr(m, "rotations", VT.QuatfArray)   # scales: constant, a default in the animation layer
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
    char_path = {name: Sdf.Path(path) for name, path in char_prim.items()}
    patch_prims = _library_patch_prims(library_file) if library_file is not None else {}
    # tens of thousands of events: their specs made with Sdf's constructors (the helpers' lookups of what
    # a new prim cannot hold yet cost a third of the layer)
    prim, attr_spec, rel_spec = Sdf.PrimSpec, Sdf.AttributeSpec, Sdf.RelationshipSpec
    varying, uniform = Sdf.VariabilityVarying, Sdf.VariabilityUniform
    with Sdf.ChangeBlock():
        define_prim(layer, SCENE, "Xform")
        if library_file is not None:
            lib = Sdf.CreatePrimInLayer(layer, LIBRARY_REF)
            lib.specifier = Sdf.SpecifierClass
            lib.referenceList.prependedItems = [
                Sdf.Reference(relative_asset_path(library_file, root.parent), Sdf.Path(N.LIBRARY))]
        events = define_prim(layer, EVENTS, "Scope")
        names = unique_names([f"Event_{i:04d}_{e.patch}" for i, e in enumerate(scene.events)])
        for e, n in zip(scene.events, names, strict=True):
            spec = prim(events, n, Sdf.SpecifierDef, S.INTERACTION_EVENT)
            if library_file is not None:
                pname = patch_prims.get(e.patch)
                if pname is None:
                    raise UsdInteractError(f"event uses patch {e.patch!r}, not in the library", where=library_file)
                rel_spec(spec, N.EVENT_PATCH, custom=False).targetPathList.explicitItems = [
                    Sdf.Path(f"{LIBRARY_REF}/Patches/{pname}")]
            try:
                targets = [char_path[c] for c in e.characters]
            except KeyError as err:
                raise UsdInteractError(f"event {e.patch!r} names unknown character {err.args[0]!r}") from None
            rel_spec(spec, N.EVENT_CHARACTERS, custom=False).targetPathList.explicitItems = targets
            attr_spec(spec, N.START_TIME, VT.Double, varying).default = float(e.start)
            attr_spec(spec, N.END_TIME, VT.Double, varying).default = float(e.end)
            attr_spec(spec, N.PATCH_NAME, VT.String, uniform, declaresCustom=True).default = e.patch
            attr_spec(spec, N.JOIN, VT.Token, uniform, declaresCustom=True).default = e.join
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
    arrays = [tl.arrays() for tl in plan.timelines]   # each timeline's frames concatenated once for all layers
    layers = {"root": _root_layer(root, scene), "character": _character_layer(root, scene, _skeletons(plan)),
              "layout": _layout_layer(root, scene, _placed(scene, plan, reuse, arrays=arrays), instanceable),
              "events": _events_layer(root, scene, keys, library_file)}
    if reuse:
        layers["anim"] = _anim_layer_reused(root, scene, plan)
        layers["units"], layers["units_manifest"] = _units_layers(root, scene, plan, arrays)
    else:
        layers["anim"] = _anim_layer_baked(root, scene, plan, arrays=arrays)
    return layers


def _target(root: Path, kind: str) -> Path:
    return root if kind == "root" else scene_layer_path(root, kind)



def _stale_tile_layers(root: Path, keep: Iterable[Path]) -> list[Path]:
    """Tile layers beside ``root`` from an earlier write that ``keep`` (this write's layers) does not hold."""
    keep = {p.name for p in keep}
    pattern = re.compile(re.escape(root.stem) + r"_(anim|units|units_manifest)_t\d+\.(usdc|usda)")
    return sorted(p for p in root.parent.iterdir() if pattern.fullmatch(p.name) and p.name not in keep)




__all__ = ["LAYER_KINDS", "TILE_KINDS", "LayoutDraft", "PlacedCharacter", "SceneWriteReport", "author_placement",
           "scene_layer_path", "tile_layer_paths"]
