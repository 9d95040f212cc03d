"""Composed scenes, as written: the method's invariants read back through pxr's UsdSkel only.

The scenes come from the real composer (built-in library: 100 characters x
60 s; Bandai mocap: 10 characters x 10 s) and are written by ``write_scene``.
Every motion figure below is recomputed from the stage with UsdSkel.Cache /
SkeletonQuery joint transforms times the SkelRoot's UsdGeom transform, and
presence from UsdGeom visibility; the project's own baking or readers are
never used (one failure message names the culprit by asking the composer's
own evaluator, after the fact). Only *where to look* comes from the writer's
metadata (each character's segment start frames, to find unit changes) and
the events layer. The 100-character scene is composed once per session, even
under pytest-xdist (see :func:`_build_once`).
"""

from __future__ import annotations

import dataclasses
import fcntl
import os
import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdSkel
from scipy.spatial.transform import Rotation

from usdinteract.actions.build import library_from_builtin, library_from_bvh
from usdinteract.compose.composer import compose
from usdinteract.connect.build import build_connectivity
from usdinteract.ground import TORSO_RADIUS
from usdinteract.patches import generate_patches, read_patterns
from usdinteract.patches.tracks import library_tracks
from usdinteract.usd.connectivity_io import write_connectivity
from usdinteract.usd.library_io import write_library
from usdinteract.usd.patches_io import write_patches
from usdinteract.usd.scene_io import layer_files, write_scene
from usdinteract.usd.validate import check_stage, format_issues

ROOT = Path(__file__).resolve().parents[1]
EVENT = "UsdInteractInteractionEvent"
MAX_ROOT_SPEED = 8.0        # m/s between consecutive frames
INTERACTION_RANGE = 3.0     # m: root (hips) ground distance of an event's two characters, at every frame of it
MIN_SHARE = 0.60            # of character-time spent inside an interaction (100 characters x 60 s)
BLEND_WINDOW = 6            # frames after a unit change that the writer's junction blend may spread over
# Boundary rotation steps may exceed the source's largest step of that joint by this factor plus this angle.
JUMP_FACTOR, JUMP_SLACK = 1.05, np.radians(2.0)


# --- reading a stage through UsdSkel -----------------------------------------------
@dataclass
class Character:
    name: str
    path: Sdf.Path
    present: np.ndarray     # (F,) bool: visible
    hips: np.ndarray        # (F, 3) world
    neck: np.ndarray        # (F, 3) world
    step: np.ndarray        # (F, J) rotation angle (rad) of each joint's local rotation from frame f-1 to f (0 at f=0)
    step_world: np.ndarray  # (F, J) the same for each joint's world rotation
    moving: np.ndarray      # (F,) largest joint displacement (m) from frame f-1 to f
    boundaries: list[int]   # frames at which the character's unit changes


@dataclass
class StageMotion:
    root: Path
    fps: float
    frames: np.ndarray
    joints: list[str]
    parents: np.ndarray
    chars: dict[str, Character]
    events: list[tuple[str, tuple[str, str], float, float]]   # (prim name, character names, start, end)


def _rot3(m: np.ndarray) -> np.ndarray:
    """Rotation parts (..., 3, 3) of row-vector affine matrices, scale removed."""
    r = m[..., :3, :3]
    return r / np.linalg.norm(r, axis=-1, keepdims=True)


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle of a b^T (..., 3, 3) pairs."""
    tr = np.einsum("...ij,...ij->...", a, b)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def read_stage(root: Path, hips_joint: str, neck_joint: str) -> StageMotion:
    stage = Usd.Stage.Open(str(root))
    assert stage, root
    frames = np.arange(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    pred = Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)
    cache, xf = UsdSkel.Cache(), UsdGeom.XformCache()
    chars: dict[str, Character] = {}
    joint_names: list[str] = []
    for prim in stage.GetPrimAtPath("/Scene/Characters").GetChildren():
        assert prim.IsA(UsdSkel.Root), prim.GetPath()
        cache.Populate(UsdSkel.Root(prim), pred)
        skel = next(p for p in Usd.PrimRange(prim, pred) if p.IsA(UsdSkel.Skeleton))
        q = cache.GetSkelQuery(UsdSkel.Skeleton(skel))
        assert q and q.GetAnimQuery(), prim.GetPath()
        joint_names = [str(j).rsplit("/", 1)[-1] for j in q.GetJointOrder()]
        parents = np.array(q.GetTopology().GetParentIndices())
        ih, ineck = joint_names.index(hips_joint), joint_names.index(neck_joint)
        img = UsdGeom.Imageable(prim)
        world = np.empty((len(frames), len(joint_names), 4, 4))
        present = np.empty(len(frames), bool)
        for i, t in enumerate(frames):
            tc = Usd.TimeCode(float(t))
            xf.SetTime(tc)
            # An instanced Skeleton's query belongs to the prototype: the placement comes from the instance proxy.
            l2w = np.asarray(xf.GetLocalToWorldTransform(skel))
            world[i] = np.asarray(q.ComputeJointSkelTransforms(tc)) @ l2w
            present[i] = img.ComputeVisibility(tc) != UsdGeom.Tokens.invisible
        pos = world[:, :, 3, :3] * mpu
        rot = _rot3(world)
        local = rot.copy()
        has_parent = parents >= 0
        # row vectors: world_j = local_j @ world_parent  ->  local_j = world_j @ world_parent^T
        local[:, has_parent] = rot[:, has_parent] @ np.swapaxes(rot[:, parents[has_parent]], -1, -2)
        step = np.zeros((len(frames), len(joint_names)))
        step[1:] = _angles(local[1:], local[:-1])
        step_world = np.zeros((len(frames), len(joint_names)))
        step_world[1:] = _angles(rot[1:], rot[:-1])
        moving = np.zeros(len(frames))
        moving[1:] = np.linalg.norm(pos[1:] - pos[:-1], axis=-1).max(axis=-1)
        anim = stage.GetPrimAtPath(UsdSkel.BindingAPI(prim).GetAnimationSourceRel().GetTargets()[0])
        starts = sorted({int(s) for s in anim.GetAttribute("usdinteract:segmentStarts").Get()})
        name = prim.GetName()
        chars[name] = Character(name, prim.GetPath(), present, pos[:, ih].copy(), pos[:, ineck].copy(),
                                step.astype(np.float32), step_world.astype(np.float32), moving,
                                [s for s in starts if s > frames[0]])
    by_path = {c.path: c.name for c in chars.values()}
    events = []
    for p in stage.Traverse():
        if p.GetTypeName() == EVENT:
            who = tuple(by_path.get(t, str(t)) for t in p.GetRelationship("characters").GetTargets())
            events.append((p.GetName(), who, p.GetAttribute("startTime").Get(), p.GetAttribute("endTime").Get()))
    return StageMotion(root, stage.GetTimeCodesPerSecond(), frames, joint_names, parents, chars, events)


# --- the invariants --------------------------------------------------------------------
def _segment_distance(p0, p1, q0, q1) -> np.ndarray:
    """Closest distance between segments p0-p1 and q0-q1 (..., 3), vectorized (Ericson, RTCD 5.1.9)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = (d1 * d1).sum(-1), (d2 * d2).sum(-1), (d2 * r).sum(-1)
    c, b = (d1 * r).sum(-1), (d1 * d2).sum(-1)
    eps = 1e-12
    denom = a * e - b * b
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.maximum(denom, eps), 0.0, 1.0), 0.0)
    t = (b * s + f) / np.maximum(e, eps)
    s = np.where(t < 0.0, np.clip(-c / np.maximum(a, eps), 0.0, 1.0), np.where(t > 1.0, np.clip(
        (b - c) / np.maximum(a, eps), 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(p0 + d1 * s[..., None] - (q0 + d2 * t[..., None]), axis=-1)


def min_torso_distance(m: StageMotion) -> tuple[float, tuple]:
    """Smallest hips-neck capsule axis distance over all frames and pairs of present characters."""
    cs = list(m.chars.values())
    hips = np.stack([c.hips for c in cs], axis=1)    # (F, N, 3)
    neck = np.stack([c.neck for c in cs], axis=1)
    live = np.stack([c.present for c in cs], axis=1)
    reach = 2 * TORSO_RADIUS + 2 * np.linalg.norm(neck - hips, axis=-1).max() + 0.01
    best, where = np.inf, None
    iu, ju = np.triu_indices(len(cs), 1)
    for f in range(hips.shape[0]):
        g = hips[f]
        near = (np.linalg.norm(g[iu] - g[ju], axis=-1) < reach) & live[f, iu] & live[f, ju]
        if not near.any():
            continue
        a, b = iu[near], ju[near]
        d = _segment_distance(hips[f, a], neck[f, a], hips[f, b], neck[f, b])
        k = int(np.argmin(d))
        if d[k] < best:
            best, where = float(d[k]), (int(m.frames[f]), cs[a[k]].name, cs[b[k]].name)
    return best, where


def max_root_speed(m: StageMotion) -> tuple[float, tuple]:
    best, where = 0.0, None
    for c in m.chars.values():
        both = c.present[1:] & c.present[:-1]
        v = np.linalg.norm(np.diff(c.hips, axis=0), axis=-1) * m.fps
        v[~both] = 0.0
        k = int(np.argmax(v))
        if v[k] > best:
            best, where = float(v[k]), (c.name, int(m.frames[k + 1]))
    return best, where


def source_steps(library) -> np.ndarray:
    """Largest per-frame local rotation change (rad) of each joint over the library's source clips."""
    out = None
    for clip in library.clips.values():
        q = np.asarray(clip.rotations, float)                       # (F, J, 4) x, y, z, w
        if q.shape[0] < 2:
            continue
        a = Rotation.from_quat(q[:-1].reshape(-1, 4))
        b = Rotation.from_quat(q[1:].reshape(-1, 4))
        step = (a.inv() * b).magnitude().reshape(q.shape[0] - 1, q.shape[1]).max(axis=0)
        out = step if out is None else np.maximum(out, step)
    return out


def _body_frame(parents: np.ndarray, src: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(frozen, world) joint masks. A root joint that never turns in the source (e.g. the Bandai set's
    ground-level ``joint_Root``; the built-in rig's root is the hips) carries nothing but the scene placement:
    its children are compared by their world rotation (where a heading correction between two units shows),
    the frozen joints themselves are not compared."""
    frozen = np.zeros(len(parents), bool)
    for j, p in enumerate(parents):
        frozen[j] = src[j] < 1e-6 and (p < 0 or frozen[p])
    world = ~frozen & np.array([p < 0 or frozen[p] for p in parents])
    return frozen, world


def boundary_jumps(m: StageMotion, src: np.ndarray, window: int) -> tuple[np.ndarray, tuple]:
    """Per joint, the largest rotation step within ``window`` frames from a unit change (both frames present),
    and the worst excess over the allowed step (excess rad, character, frame, joint).

    Steps are of local rotations, except for the body's root (see :func:`_body_frame`): world rotations."""
    allowed = src * JUMP_FACTOR + JUMP_SLACK
    frozen, world = _body_frame(m.parents, src)
    top = np.zeros(len(m.joints))
    worst = (-np.inf, None, None, None)
    f0 = int(m.frames[0])
    for c in m.chars.values():
        idx = sorted({b - f0 + k for b in c.boundaries for k in range(window + 1)} & set(range(1, len(m.frames))))
        idx = np.array([i for i in idx if c.present[i] and c.present[i - 1]], np.int64)
        if not idx.size:
            continue
        s = np.where(world[None], c.step_world[idx], c.step[idx]).astype(float)   # (B, J)
        s[:, frozen] = 0.0
        top = np.maximum(top, s.max(axis=0))
        ex = np.where(frozen[None], -np.inf, s - allowed[None])
        i, j = np.unravel_index(int(np.argmax(ex)), ex.shape)
        if ex[i, j] > worst[0]:
            worst = (float(ex[i, j]), c.name, int(m.frames[idx[i]]), m.joints[j])
    return top, worst


def interaction_share(m: StageMotion) -> float:
    f0 = int(m.frames[0])
    busy = {n: np.zeros(len(m.frames), bool) for n in m.chars}
    for _, who, t0, t1 in m.events:
        for n in who:
            busy[n][int(t0) - f0:int(t1) - f0 + 1] = True
    present = sum(int(c.present.sum()) for c in m.chars.values())
    inside = sum(int((busy[n] & c.present).sum()) for n, c in m.chars.items())
    return inside / max(present, 1)


def event_problems(m: StageMotion) -> list[str]:
    """Events whose characters are missing, absent, frozen or out of interaction range during them."""
    out = []
    f0, f1 = int(m.frames[0]), int(m.frames[-1])
    for name, who, t0, t1 in m.events:
        if len(who) != 2 or any(n not in m.chars for n in who) or who[0] == who[1]:
            out.append(f"{name}: characters {who}")
            continue
        if not (f0 <= t0 <= t1 <= f1) or float(t0) != int(t0) or float(t1) != int(t1):
            out.append(f"{name}: times [{t0}, {t1}] not whole frames in [{f0}, {f1}]")
            continue
        sl = slice(int(t0) - f0, int(t1) - f0 + 1)
        a, b = (m.chars[n] for n in who)
        still = []
        for c in (a, b):
            if not c.present[sl].all():
                out.append(f"{name}: {c.name} not present over [{t0:g}, {t1:g}]")
            if t1 - t0 >= 2 and c.moving[int(t0) - f0 + 1:int(t1) - f0 + 1].max() < 0.005:
                still.append(c.name)
        # Both act during an event; one that the stage's end cuts may end before the partner's first unit.
        if len(still) == 2 or (still and t1 < f1):
            out.append(f"{name}: {', '.join(still)} do(es) not move during [{t0:g}, {t1:g}]")
        gap = np.hypot(a.hips[sl, 0] - b.hips[sl, 0], a.hips[sl, 2] - b.hips[sl, 2])
        if gap.max() >= INTERACTION_RANGE:
            out.append(f"{name}: {a.name}-{b.name} {gap.max():.2f} m apart at frame {int(t0) + int(np.argmax(gap))}")
    return out


def layer_bytes(root: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in layer_files(root)}


def _torso_joints(library) -> tuple[str, str]:
    """The joints the patch search's torso capsule spans (hips to neck, as patches.tracks picks them)."""
    sk = next(iter(library.clips.values())).skeleton
    r = sk.roles
    return sk.joint_names[r["hips"]], sk.joint_names[r.get("neck", r.get("head", r["hips"]))]


def _library_stage(lib, patches, table, folder: Path) -> Path:
    path = folder / "LIB.usda"
    write_library(lib, path)
    write_patches(path, lib, patches)
    write_connectivity(path, table)
    return path


# --- the built-in library: 100 characters x 60 s ------------------------------------
def _shared_folder(tmp_path_factory, name: str) -> Path:
    """A folder every pytest-xdist worker of this session sees (the session's own temp dir without xdist)."""
    base = tmp_path_factory.getbasetemp()
    return (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / name


def _build_once(folder: Path, build) -> None:
    """Run ``build(folder)`` in the first process that gets here; the others wait for it and reuse the folder.

    Module fixtures run once per xdist worker: without this, each worker that
    draws one of these tests would compose the 100-character scene again.
    """
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        if not (folder / ".done").exists():
            build(folder)
            (folder / ".done").touch()


@pytest.fixture(scope="module")
def builtin(tmp_path_factory):
    """(library, patches, table, LIB stage, composed 100 x 60 s scene, its write report) and the shared folder."""
    lib = library_from_builtin()
    folder = _shared_folder(tmp_path_factory, "composed-builtin")

    def build(d: Path) -> None:
        pats = read_patterns(ROOT / "examples" / "builtin" / "patterns.toml", set(lib.labels()))
        patches = generate_patches(lib, pats, workers=1, progress=False)
        table = build_connectivity(lib, patches, progress=False)
        lib_path = _library_stage(lib, patches, table, d / "lib")
        scene = compose(lib, patches, table, characters=100, seconds=60.0, arena=(20.0, 20.0), seed=0,
                        tracks=library_tracks(lib))
        # Sizing the baked form is a report figure only: it never changes the written layers.
        rep = write_scene(scene, lib, d / "a" / "SCENE.usda", library_path=lib_path, baked_size="extrapolate")
        (d / "data.pkl").write_bytes(pickle.dumps((patches, table, scene, rep)))

    _build_once(folder, build)
    patches, table, scene, rep = pickle.loads((folder / "data.pkl").read_bytes())
    return lib, patches, table, folder / "lib" / "LIB.usda", scene, rep


@pytest.fixture(scope="module")
def crowd(builtin):
    lib, _, _, _, scene, rep = builtin
    return scene, rep, read_stage(rep.root, *_torso_joints(lib))


def test_crowd_scene_passes_check(crowd):
    _, rep, _ = crowd
    issues = check_stage(rep.root)
    assert not [i for i in issues if i.is_error], format_issues(issues)


def _who_placed_it(lib, scene, where: tuple) -> str:
    """Diagnosis for a failure message only: the composed Scene's own tracks at the stage's worst frame."""
    from usdinteract.compose.composer import segment_points
    from usdinteract.patches.tracks import P

    f, a, b = where
    by = {c.name: c for c in scene.characters}
    pa, pb = (segment_points(library_tracks(lib), by[n], scene.frames)[f] for n in (a, b))
    d = float(_segment_distance(pa[P["hips"]], pa[P["neck"]], pb[P["hips"]], pb[P["neck"]]))
    culprit = "the composer placed them so" if d < 2 * TORSO_RADIUS else "the writer moved them"
    return f"the composed Scene's own segments put them {d:.3f} m apart there: {culprit}"


def test_check_catches_events_that_disagree_with_the_animation(builtin, tmp_path):
    """The event check is not vacuous on a composed scene: events moved by 3 frames are reported."""
    *_, rep = builtin
    for p in layer_files(rep.root):
        (tmp_path / p.name).write_bytes(p.read_bytes())
    ev_layer = Sdf.Layer.FindOrOpen(str(tmp_path / "SCENE_events.usda"))
    lib_spec = ev_layer.GetPrimAtPath("/Scene/Library")  # re-anchor the library reference for the copy
    old = lib_spec.referenceList.prependedItems[0]
    lib_spec.referenceList.prependedItems = [Sdf.Reference(str((rep.root.parent / old.assetPath).resolve()),
                                                           old.primPath)]
    moved = []
    for ev in list(ev_layer.GetPrimAtPath("/Scene/Events").nameChildren)[:3]:
        for a in ("startTime", "endTime"):
            ev.attributes[a].default = ev.attributes[a].default + 3.0
        moved.append(str(ev.path))
    ev_layer.Save()
    issues = [i for i in check_stage(tmp_path / "SCENE.usda") if i.is_error]
    on_events = [i for i in issues if i.site in moved]
    assert {i.site for i in on_events} == set(moved), format_issues(issues)
    assert all("should start" in i.message for i in on_events), format_issues(issues)
    # The rest: the characters' patch segments the moved events no longer cover.
    assert all(i.site.startswith("/Scene/Characters/") and "outside every event" in i.message
               for i in issues if i not in on_events), format_issues(issues)


def test_crowd_torsos_never_penetrate(builtin, crowd):
    scene, _, m = crowd
    assert len(m.chars) >= 90
    d, where = min_torso_distance(m)
    print(f"min torso axis distance {d:.3f} m at {where}")
    assert d >= 2 * TORSO_RADIUS - 1e-4, (f"torsos {d:.3f} m apart (< {2 * TORSO_RADIUS} m) at frame {where[0]} "
                                          f"({where[1]}, {where[2]}); {_who_placed_it(builtin[0], scene, where)}")


def test_crowd_roots_move_at_human_speed(crowd):
    _, _, m = crowd
    v, where = max_root_speed(m)
    print(f"max root speed {v:.2f} m/s at {where}")
    assert v <= MAX_ROOT_SPEED, (v, where)


def test_crowd_unit_changes_do_not_pop(builtin, crowd):
    """Across each unit change, and over the writer's blend after it, no joint turns faster than the source does."""
    lib = builtin[0]
    _, rep, m = crowd
    src = source_steps(lib)
    assert sum(len(c.boundaries) for c in m.chars.values()) > 1000
    at, worst_at = boundary_jumps(m, src, 0)
    top, worst = boundary_jumps(m, src, BLEND_WINDOW)
    ratio = np.where(src > 1e-6, top / np.maximum(src, 1e-6), 0.0)
    print(f"boundary step max {np.degrees(at.max()):.1f} deg, within blend window {np.degrees(top.max()):.1f} deg, "
          f"source max {np.degrees(src.max()):.1f} deg; worst joint ratio {ratio.max():.2f} "
          f"({m.joints[int(np.argmax(ratio))]}); closest to the limit: {np.degrees(worst[0]):.1f} deg at "
          f"{worst[1:]}; {rep.blends} blends")
    assert worst_at[0] <= 0.0, f"unit change: {np.degrees(worst_at[0]):.1f} deg over the source at {worst_at[1:]}"
    assert worst[0] <= 0.0, f"blend window: {np.degrees(worst[0]):.1f} deg over the source at {worst[1:]}"


def test_crowd_events_agree_with_the_animation(crowd):
    scene, _, m = crowd
    assert len(m.events) == len(scene.events) > 100
    problems = event_problems(m)
    assert not problems, f"{len(problems)} events: " + "; ".join(problems[:10])


def test_crowd_interaction_share(crowd):
    _, _, m = crowd
    share = interaction_share(m)
    print(f"interaction share {share:.1%} of character-time ({len(m.chars)} characters, {len(m.events)} events)")
    # Depends on the composer (usdinteract/compose), not on the writer: a failure here is the composer's share.
    assert share >= MIN_SHARE, f"composer: only {share:.1%} of character-time is inside an interaction"


def test_same_inputs_give_byte_identical_layers(builtin):
    lib, patches, table, lib_path, scene, rep = builtin
    # A sibling of the first scene's folder, so the relative path to the library is the same.
    tag = os.environ.get("PYTEST_XDIST_WORKER", "main")
    again = write_scene(scene, lib, lib_path.parent.parent / f"b-{tag}" / "SCENE.usda", library_path=lib_path,
                        baked_size="extrapolate")
    first, second = layer_bytes(rep.root), layer_bytes(again.root)
    assert len(first) == 7 and first == second
    # The whole chain, composer included: the same seed twice gives the same bytes, another seed other bytes.
    small = {}
    for key, seed in (("x", 3), ("y", 3), ("z", 4)):
        sc = compose(lib, patches, table, characters=12, seconds=8.0, arena=(8.0, 8.0), seed=seed,
                     tracks=library_tracks(lib))
        small[key] = layer_bytes(write_scene(sc, lib, lib_path.parent.parent / f"{key}-{tag}" / "SCENE.usda",
                                             library_path=lib_path, baked_size="extrapolate").root)
    assert small["x"] == small["y"]
    assert small["x"] != small["z"]


# --- real mocap: the Bandai library ---------------------------------------------------
# The full patterns file takes minutes to search; two greeting patterns (both characters start in
# the walking pose, which the library can walk in) at a reduced top_k compose a real scene in seconds.
BANDAI_PATTERNS = ("bow_greeting", "call_respond")


@pytest.fixture(scope="module")
def bandai(bandai_dir, tmp_path_factory):
    lib = library_from_bvh(annotations=ROOT / "examples" / "bandai" / "annotations.toml")
    pats = [dataclasses.replace(p, top_k=2)
            for p in read_patterns(ROOT / "examples" / "bandai" / "patterns.toml", set(lib.labels()))
            if p.name in BANDAI_PATTERNS]
    assert len(pats) == len(BANDAI_PATTERNS)
    patches = generate_patches(lib, pats, workers=1, progress=False)
    table = build_connectivity(lib, patches, progress=False)
    folder = tmp_path_factory.mktemp("bandai")
    lib_path = _library_stage(lib, patches, table, folder)
    scene = compose(lib, patches, table, characters=10, seconds=10.0, arena=(8.0, 8.0), seed=0,
                    tracks=library_tracks(lib))
    rep = write_scene(scene, lib, folder / "scene" / "SCENE.usda", library_path=lib_path)
    return lib, scene, rep, read_stage(rep.root, *_torso_joints(lib))


def test_bandai_scene(bandai):
    lib, scene, rep, m = bandai
    assert len(scene.events) >= 3 and rep.events == len(scene.events)
    issues = check_stage(rep.root)
    assert not [i for i in issues if i.is_error], format_issues(issues)
    d, where = min_torso_distance(m)
    v, vwhere = max_root_speed(m)
    src = source_steps(lib)
    top, worst = boundary_jumps(m, src, BLEND_WINDOW)
    print(f"bandai: {len(m.chars)} characters, {len(m.events)} events, {rep.blends} blends, "
          f"min torso distance {d:.3f} m, max root speed {v:.2f} m/s, share {interaction_share(m):.1%}, "
          f"unit-change step max {np.degrees(top.max()):.1f} deg (source {np.degrees(src.max()):.1f}), "
          f"worst excess {np.degrees(worst[0]):.1f} deg at {worst[1:]}")
    assert d >= 2 * TORSO_RADIUS - 1e-4, (d, where)
    assert v <= MAX_ROOT_SPEED, (v, vwhere)
    assert not event_problems(m)
    assert worst[0] <= 0.0, f"unit change: {np.degrees(worst[0]):.1f} deg over the source at {worst[1:]}"
