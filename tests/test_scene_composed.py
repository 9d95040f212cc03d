"""Composed scenes, as written: the method's invariants read back through pxr's UsdSkel only.

The scenes come from the real composer (built-in library: 100 characters x
60 s; Bandai mocap: 10 characters x 10 s) and are written by ``write_scene``.
Every motion figure below is recomputed from the stage with UsdSkel.Cache /
SkeletonQuery joint transforms times the SkelRoot's UsdGeom transform, and
presence from UsdGeom visibility; the project's own baking or readers are
never used (one failure message names the culprit by asking the composer's
own evaluator, after the fact). Only *where to look* comes from the writer's
metadata (each character's segment start frames, to find unit changes) and
the events layer. The stage reading and the shared invariants (torso distance,
root speed, every character animated) are ``helpers``'; the 100-character scene
is composed, written and read back once per run, even under pytest-xdist (the
``build_once`` fixture; two workers read half the characters each).
"""

from __future__ import annotations

import dataclasses
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
from helpers import (
    BANDAI_PATTERNS_FILE,
    MAX_ROOT_SPEED,
    TORSO_RADIUS,
    StageMotion,
    assert_every_character_animated,
    assert_no_torso_penetration,
    assert_root_speed,
    assert_valid_stage,
    max_root_speed,
    merge_stage_motions,
    min_torso_distance,
    read_stage_motion,
    segment_distance,
    torso_joints,
)
from pxr import Sdf
from scipy.spatial.transform import Rotation

from usdinteract.compose.composer import compose
from usdinteract.connect.build import build_connectivity
from usdinteract.patches import generate_patches, read_patterns
from usdinteract.patches.tracks import library_tracks
from usdinteract.usd.connectivity_io import write_connectivity
from usdinteract.usd.library_io import write_library
from usdinteract.usd.patches_io import write_patches
from usdinteract.usd.scene_io import layer_files, write_scene
from usdinteract.usd.validate import check_stage, format_issues

INTERACTION_RANGE = 3.0     # m: root (hips) ground distance of an event's two characters, at every frame of it
MIN_SHARE = 0.60            # of character-time spent inside an interaction (100 characters x 60 s)
BLEND_WINDOW = 6            # frames after a unit change that the writer's junction blend may spread over
# Boundary rotation steps may exceed the source's largest step of that joint by this factor plus this angle.
JUMP_FACTOR, JUMP_SLACK = 1.05, np.radians(2.0)


# --- the invariants (the shared ones: helpers) ----------------------------------------------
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
    """Events whose characters are missing, absent, frozen or out of interaction range during them.

    An event holds 2-4 characters (patterns of 3-4 characters): each must act and stand within range of
    the nearest of the others.
    """
    out = []
    f0, f1 = int(m.frames[0]), int(m.frames[-1])
    for name, who, t0, t1 in m.events:
        if not 2 <= len(who) <= 4 or any(n not in m.chars for n in who) or len(set(who)) != len(who):
            out.append(f"{name}: characters {who}")
            continue
        if not (f0 <= t0 <= t1 <= f1) or float(t0) != int(t0) or float(t1) != int(t1):
            out.append(f"{name}: times [{t0}, {t1}] not whole frames in [{f0}, {f1}]")
            continue
        sl = slice(int(t0) - f0, int(t1) - f0 + 1)
        chars = [m.chars[n] for n in who]
        still = []
        for c in chars:
            if not c.present[sl].all():
                out.append(f"{name}: {c.name} not present over [{t0:g}, {t1:g}]")
            if t1 - t0 >= 2 and c.moving[int(t0) - f0 + 1:int(t1) - f0 + 1].max() < 0.005:
                still.append(c.name)
        # All act during an event; one that the stage's end cuts may end before a partner's first unit, or
        # within its first second before any's (a pattern opening on idle, e.g. face_off).
        cut_early = t1 == f1 and t1 - t0 < m.fps
        if (len(still) == len(chars) and not cut_early) or (still and t1 < f1):
            out.append(f"{name}: {', '.join(still)} do(es) not move during [{t0:g}, {t1:g}]")
        hips = np.stack([c.hips[sl] for c in chars])                                   # (N, T, 3)
        gap = np.hypot(hips[:, None, :, 0] - hips[None, :, :, 0], hips[:, None, :, 2] - hips[None, :, :, 2])
        gap[np.arange(len(chars)), np.arange(len(chars))] = np.inf
        nearest = gap.min(axis=1)                                                      # (N, T)
        i, k = np.unravel_index(int(np.argmax(nearest)), nearest.shape)
        if nearest[i, k] >= INTERACTION_RANGE:
            j = int(np.argmin(gap[i, :, k]))
            out.append(f"{name}: {chars[i].name}-{chars[j].name} {nearest[i, k]:.2f} m apart at frame {int(t0) + k}")
    return out


def layer_bytes(root: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in layer_files(root)}


def _library_stage(lib, patches, table, folder: Path) -> Path:
    path = folder / "LIB.usda"
    write_library(lib, path)
    write_patches(path, lib, patches)
    write_connectivity(path, table)
    return path


# --- the built-in library: 100 characters x 60 s ------------------------------------
@pytest.fixture(scope="module")
def builtin(build_once, builtin_lib, builtin_patches, builtin_table, builtin_tracks, builtin_connected):
    """(library, patches, table, LIB stage, composed 100 x 60 s scene, its write report, the stage read back).

    Composed and written once per run (``build_once``), even under pytest-xdist; read back in two halves,
    each xdist worker starting with its own half, so that two workers share the reading.
    """
    def build(d: Path) -> None:
        scene = compose(builtin_lib, builtin_patches, builtin_table, characters=100, seconds=60.0,
                        arena=(20.0, 20.0), seed=0, tracks=builtin_tracks)
        # Sizing the baked form is a report figure only: it never changes the written layers.
        rep = write_scene(scene, builtin_lib, d / "a" / "SCENE.usda", library_path=builtin_connected,
                          baked_size="extrapolate")
        (d / "data.pkl").write_bytes(pickle.dumps((scene, rep)))

    folder = build_once("composed-builtin", build)
    scene, rep = pickle.loads((folder / "data.pkl").read_bytes())
    joints = torso_joints(builtin_lib)

    def read_half(k: int) -> StageMotion:
        def build_half(d: Path) -> None:
            (d / "motion.pkl").write_bytes(pickle.dumps(read_stage_motion(rep.root, *joints, part=(k, 2))))

        return pickle.loads((build_once(f"composed-builtin-read-{k}", build_half) / "motion.pkl").read_bytes())

    mine = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw")) % 2
    halves = {k: read_half(k) for k in (mine, 1 - mine)}
    motion = merge_stage_motions([halves[0], halves[1]])
    return builtin_lib, builtin_patches, builtin_table, builtin_connected, scene, rep, motion


@pytest.fixture(scope="module")
def crowd(builtin):
    *_, scene, rep, motion = builtin
    return scene, rep, motion


def test_crowd_scene_passes_check(crowd):
    _, rep, _ = crowd
    assert_valid_stage(rep.root)


def _who_placed_it(lib, scene, where: tuple) -> str:
    """Diagnosis for a failure message only: the composed Scene's own tracks at the stage's worst frame."""
    from usdinteract.compose.composer import segment_points
    from usdinteract.patches.tracks import P

    f, a, b = where
    by = {c.name: c for c in scene.characters}
    pa, pb = (segment_points(library_tracks(lib), by[n], scene.frames)[f] for n in (a, b))
    d = float(segment_distance(pa[P["hips"]], pa[P["neck"]], pb[P["hips"]], pb[P["neck"]]))
    culprit = "the composer placed them so" if d < 2 * TORSO_RADIUS else "the writer moved them"
    return f"the composed Scene's own segments put them {d:.3f} m apart there: {culprit}"


def test_check_catches_events_that_disagree_with_the_animation(builtin, tmp_path):
    """The event check is not vacuous on a composed scene: events moved by 3 frames are reported."""
    rep = builtin[5]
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
    d = assert_no_torso_penetration(m, explain=lambda where: _who_placed_it(builtin[0], scene, where))
    print(f"min torso axis distance {d:.3f} m at {min_torso_distance(m)[1]}")


def test_crowd_roots_move_at_human_speed(crowd):
    _, _, m = crowd
    v = assert_root_speed(m, MAX_ROOT_SPEED)
    print(f"max root speed {v:.2f} m/s at {max_root_speed(m)[1]}")


def test_crowd_characters_are_all_animated(crowd):
    _, _, m = crowd
    assert_every_character_animated(m)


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


def test_same_inputs_give_byte_identical_layers(builtin, builtin_tracks):
    lib, patches, table, lib_path, scene, rep, _ = builtin
    # A sibling of the first scene's folder, so the relative path to the library is the same.
    tag = os.environ.get("PYTEST_XDIST_WORKER", "main")
    folder = rep.root.parent.parent
    again = write_scene(scene, lib, folder / f"b-{tag}" / "SCENE.usda", library_path=lib_path,
                        baked_size="extrapolate")
    first, second = layer_bytes(rep.root), layer_bytes(again.root)
    assert len(first) == 7 and first == second
    # The whole chain, composer included: the same seed twice gives the same bytes, another seed other bytes.
    small = {}
    for key, seed in (("x", 3), ("y", 3), ("z", 4)):
        sc = compose(lib, patches, table, characters=12, seconds=8.0, arena=(8.0, 8.0), seed=seed,
                     tracks=builtin_tracks)
        small[key] = layer_bytes(write_scene(sc, lib, folder / f"{key}-{tag}" / "SCENE.usda",
                                             library_path=lib_path, baked_size="extrapolate").root)
    assert small["x"] == small["y"]
    assert small["x"] != small["z"]


def test_small_scene_keeps_the_invariants(small_scene, small_scene_object, builtin_lib):
    """The suite's shared 12-character scene (``small_scene``) is valid and physical as well."""
    assert_valid_stage(small_scene)
    m = read_stage_motion(small_scene, *torso_joints(builtin_lib))
    assert len(m.chars) == len(small_scene_object.characters) and len(m.events) == len(small_scene_object.events)
    assert_no_torso_penetration(m)
    assert_root_speed(m, MAX_ROOT_SPEED)
    assert_every_character_animated(m)
    assert not event_problems(m)


# --- real mocap: the Bandai library ---------------------------------------------------
# The full patterns file takes minutes to search; two greeting patterns (both characters start in
# the walking pose, which the library can walk in) at a reduced top_k compose a real scene in seconds.
BANDAI_PATTERNS = ("bow_greeting", "call_respond")


@pytest.fixture(scope="module")
def bandai(bandai_lib, tmp_path_factory):
    lib = bandai_lib
    pats = [dataclasses.replace(p, top_k=2) for p in read_patterns(BANDAI_PATTERNS_FILE, set(lib.labels()))
            if p.name in BANDAI_PATTERNS]
    assert len(pats) == len(BANDAI_PATTERNS)
    patches = generate_patches(lib, pats, workers=1, progress=False)
    table = build_connectivity(lib, patches, progress=False)
    folder = tmp_path_factory.mktemp("bandai")
    lib_path = _library_stage(lib, patches, table, folder)
    scene = compose(lib, patches, table, characters=10, seconds=10.0, arena=(8.0, 8.0), seed=0,
                    tracks=library_tracks(lib))
    rep = write_scene(scene, lib, folder / "scene" / "SCENE.usda", library_path=lib_path)
    return lib, scene, rep, read_stage_motion(rep.root, *torso_joints(lib))


def test_bandai_scene(bandai):
    lib, scene, rep, m = bandai
    assert len(scene.events) >= 3 and rep.events == len(scene.events)
    assert_valid_stage(rep.root)
    d, where = min_torso_distance(m)
    v, vwhere = max_root_speed(m)
    src = source_steps(lib)
    top, worst = boundary_jumps(m, src, BLEND_WINDOW)
    print(f"bandai: {len(m.chars)} characters, {len(m.events)} events, {rep.blends} blends, "
          f"min torso distance {d:.3f} m, max root speed {v:.2f} m/s, share {interaction_share(m):.1%}, "
          f"unit-change step max {np.degrees(top.max()):.1f} deg (source {np.degrees(src.max()):.1f}), "
          f"worst excess {np.degrees(worst[0]):.1f} deg at {worst[1:]}")
    assert_no_torso_penetration(m)
    assert_root_speed(m, MAX_ROOT_SPEED)
    assert_every_character_animated(m)
    assert not event_problems(m)
    assert worst[0] <= 0.0, f"unit change: {np.degrees(worst[0]):.1f} deg over the source at {worst[1:]}"
