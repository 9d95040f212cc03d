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
  + rotateY) carries each segment's ground placement; a character composed
  for a body of other legs (``SceneCharacter.stride``, ``compose --character``)
  also has a uniform ``xformOp:scale``: the library body at that size, its
  strides as long (the clips stay shared). /Scene/Looks holds a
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
``joints`` and the constant identity ``scales`` (a default value) stay on the
anchoring SkelAnimation; the clips carry only the translations/rotations
samples (``SCENE_units_manifest.usda`` says so).
Junctions whose pose jump exceeds ``blend_tolerance`` (real mocap; the
built-in units meet in identical poses) get a short baked blend clip: the
next unit's first frames plus a smoothstep-decaying offset to the previous
pose, appended to the same units timeline. ``reuse=False`` writes the same
motion fully baked (joint samples per frame, identity root transform).

What plays when (units timelines, pieces, blends, baking) is planned by
:mod:`usdinteract.compose.playback`, the body mesh made by
:mod:`usdinteract.compose.body`; each layer is built by
:mod:`usdinteract.usd.scene_layers` and a tiled scene written by
:mod:`usdinteract.usd.scene_tiles`; this module writes a scene (checking its
inputs) and reads written ones.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from ..actions.library import MotionLibrary
from ..atomic import atomic_dir_outputs
from ..compose.playback import PlaybackPlan, plan_playback
from ..compose.scene import Scene, SceneCharacter, SceneEvent
from ..errors import UsdInteractError
from . import names as N
from .names import CHARACTERS, EVENTS
from .scene_layers import (
    LAYER_KINDS,
    TILE_KINDS,
    SceneWriteReport,
    _anim_layer_baked,
    _build,
    _character_layer,
    _events_layer,
    _layout_layer,
    _placed,
    _root_layer,
    _skeletons,
    _stale_tile_layers,
    _target,
    scene_layer_path,
    tile_layer_paths,
)
from .scene_tiles import TiledWrite, scene_tiles, write_tiled
from .stage import (
    save_layer_as,
    unique_names,
)

_BAKED_AUTO_LIMIT = 200_000  # character-frames above which the baked size is extrapolated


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



def scene_keys(scene: Scene) -> dict[str, str]:
    """Each character's prim name under /Scene/Characters (its name, made a unique valid identifier)."""
    return dict(zip([c.name for c in scene.characters], unique_names([c.name for c in scene.characters]),
                    strict=True))


def events_layer(scene: Scene, root: str | Path, library_path: str | Path | None) -> Sdf.Layer:
    """The scene's events layer (``SCENE_events.usda``) as :func:`write_scene` writes it, in memory: for a
    writer of other character layers (a retargeted scene) to save with its own."""
    return _events_layer(Path(root), scene, scene_keys(scene), Path(library_path) if library_path else None)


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
    tiles it shows. ``workers`` processes (None: the machine's cores; this
    one among them, beside a pool of one fewer) or the Dask ``scheduler``
    (whose workers see the output folder) plan and write the tiles' layers;
    the bytes are the same whichever does.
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
    tiles = scene_tiles(scene)
    if tiles is not None:
        return write_tiled(root, scene, library, tiles, reuse, lib_file, blend_frames, blend_tolerance,
                            instanceable, workers, scheduler, progress, t_start, plant_feet)
    plan = plan_playback(scene, library, blend_frames, blend_tolerance, keys=list(scene_keys(scene).values()),
                         plant_feet=plant_feet)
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



def tiled_write(path: str | Path, tiles: Sequence[str], *, reuse: bool = True,
                library_path: str | Path | None = None, blend_frames: int = 6, blend_tolerance: float = 0.01,
                instanceable: bool = False, plant_feet: bool = True) -> TiledWrite:
    """A tiled scene's write (:class:`~.scene_tiles.TiledWrite`, ``with``: atomic) whose tiles' layers are
    written as each tile is composed, before the scene is merged: the layers and bytes of :func:`write_scene`
    for the same scene and arguments. ``tiles``: the names of the tiles with characters, in grid order."""
    t_start = time.perf_counter()
    root = Path(path)
    if root.suffix != ".usda":
        raise UsdInteractError("the scene root layer must be a .usda file", where=root)
    root.parent.mkdir(parents=True, exist_ok=True)
    lib_file = Path(library_path) if library_path is not None else None
    if lib_file is not None and not lib_file.is_file():
        raise UsdInteractError("no such library stage", where=lib_file)
    return TiledWrite(root, list(tiles), reuse, lib_file, blend_frames, blend_tolerance, instanceable, plant_feet,
                      t_start)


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
           "scene_layer_path", "tile_layer_paths", "tiled_write", "write_scene"]
