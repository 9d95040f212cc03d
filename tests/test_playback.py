"""Scene playback planning without USD: frame maps, clip times, placement, junction blends, baking."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from usdinteract.actions.build import library_from_builtin
from usdinteract.compose import body, planted_runs, playback, playback_data
from usdinteract.compose.body import body_mesh
from usdinteract.compose.playback import bake_character, bake_scene, plan_playback, root_joints
from usdinteract.compose.scene import Scene, SceneCharacter, Segment
from usdinteract.errors import UsdInteractError
from usdinteract.ground import turn_and_move
from usdinteract.motion.fk import forward_kinematics
from usdinteract.patches.bake import place_clip


@pytest.fixture(scope="module")
def lib():
    return library_from_builtin()


def _end(lib, seg: Segment) -> tuple[float, float, float]:
    clip = place_clip(lib.unit_motion(lib.unit(seg.unit)), seg.x, seg.z, seg.yaw)
    g, h = clip.root_positions()[-1], clip.headings()[-1]
    return float(g[0]), float(g[2]), float(h)


def _chain(lib, name, units, start, x, z, yaw, gap=0) -> SceneCharacter:
    segs, t = [], start
    for u in units:
        seg = Segment(u, t, x, z, yaw)
        segs.append(seg)
        x, z, yaw = _end(lib, seg)
        t += lib.unit(u).num_frames + gap
    return SceneCharacter(name, segs)


def _pop() -> SceneCharacter:
    """A jab cut mid-way, then an idle from stance: a real pose jump at frame 7."""
    return SceneCharacter("pop", [Segment("builtin_jab", 0, 0.5, -1.0, 0.4, count=7),
                                  Segment("builtin_idle", 7, 0.5, -1.0, 0.4)])


@pytest.fixture(scope="module")
def scene(lib):
    chars = [
        _chain(lib, "walker", ["builtin_walk", "builtin_turn_left", "builtin_walk", "builtin_jab"], 5, 1.0, 2.0, 0.3,
               gap=3),
        _chain(lib, "late", ["builtin_idle", "builtin_straight"], 40, -2.0, 0.0, 2.8),
        _pop(),
        # already in progress at frame 0, cut short by an overriding segment, then a short unit held to the end
        SceneCharacter("cut", [Segment("builtin_walk", -10, 0.0, 0.0, -1.0), Segment("builtin_idle", 12, 0.0, 0.0, -1.0),
                               Segment("builtin_jab", 20, 0.3, 0.2, -0.5, first=3, count=5)]),
    ]
    return Scene(fps=lib.fps, frames=150, characters=chars, events=[])


@pytest.fixture(scope="module")
def plan(lib, scene):
    return plan_playback(scene, lib)


def _reference_world(lib, ch: SceneCharacter, frames: int) -> np.ndarray:
    """Independent baking: each segment placed by place_clip, held between segments and before the first."""
    segs = sorted(ch.segments, key=lambda s: s.start)
    placed = []
    for s in segs:
        clip = place_clip(lib.unit_motion(lib.unit(s.unit)), s.x, s.z, s.yaw)  # placed at unit frame 0
        placed.append(clip.positions)
    out = np.empty((frames, placed[0].shape[1], 3))
    for t in range(frames):
        k = max([i for i, s in enumerate(segs) if s.start <= t], default=0)
        out[t] = placed[k][int(np.clip(t - segs[k].start, 0, len(placed[k]) - 1))]
    return out


def _baked_world(plan, c) -> np.ndarray:
    tl = plan.timelines[c.timeline]
    rot, tr = bake_character(c, tl, plan.frames)
    return forward_kinematics(tl.skeleton, rot, tr)[1]


def _held(times: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index of the key that holds at each frame (last key at or before it)."""
    return np.searchsorted(times, t, side="right") - 1


def test_modules_need_no_usd():
    for mod in (playback, playback_data, planted_runs, body):
        tree = ast.parse(Path(mod.__file__).read_text())
        names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        names += [("." * n.level) + (n.module or "") for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        assert not [n for n in names if n.startswith("pxr") or n.startswith("..usd")], (mod.__name__, names)


def test_pieces_cover_every_frame(plan, scene):
    assert [c.name for c in plan.characters] == [c.name for c in scene.characters]
    for c in plan.characters:
        tl = plan.timelines[c.timeline]
        assert c.pieces[0].start >= 0 and c.pieces[-1].until == scene.frames - 1
        for a, b in zip(c.pieces, c.pieces[1:], strict=False):
            assert b.start == a.until + 1  # contiguous: no frame left unplanned, none planned twice
        idx, which = c.frame_map(scene.frames)
        assert idx.shape == which.shape == (scene.frames,)
        assert (0 <= idx).all() and (idx < tl.length).all()
        assert (np.diff(which) >= 0).all() and which[-1] == len(c.pieces) - 1
        for i, p in enumerate(c.pieces):
            span = np.arange(p.start, p.until + 1)
            assert (which[span] == i).all()
            assert (idx[span] == p.frame + np.minimum(span - p.start, p.count - 1)).all()  # plays, then holds
        assert (idx[: c.pieces[0].start] == c.pieces[0].frame).all()  # before the first segment: its first pose


def test_clip_times_give_the_frame_map(plan, scene):
    t = np.arange(scene.frames)
    for c in plan.characters:
        keys = c.clip_times()
        assert keys[0, 0] == 0.0 and keys[-1, 0] == scene.frames - 1 and (np.diff(keys[:, 0]) >= 0).all()
        k = _held(keys[:, 0], t)
        nxt = np.minimum(k + 1, len(keys) - 1)
        span = keys[nxt, 0] - keys[k, 0]
        w = np.where(span > 0, (t - keys[k, 0]) / np.where(span > 0, span, 1.0), 0.0)
        shown = keys[k, 1] + w * (keys[nxt, 1] - keys[k, 1])
        assert np.abs(shown - c.frame_map(scene.frames)[0]).max() < 1e-9, c.name


def test_unblended_playback_is_the_segments_placed(lib, plan, scene):
    for ch, c in zip(scene.characters[:2], plan.characters[:2], strict=True):
        assert c.jumps == c.jumps_blended and max(c.jumps, default=0.0) < 0.01  # built-in units meet in one pose
        assert np.abs(_baked_world(plan, c) - _reference_world(lib, ch, scene.frames)).max() < 1e-9, ch.name
    cut = plan.characters[3]
    assert cut.segment_units == ["builtin_walk", "builtin_idle", "builtin_jab"]
    assert cut.segment_starts == [0, 12, 20] and cut.segment_ends == [11, 19, 149]
    assert plan.unit_count == len({s.unit for ch in scene.characters for s in ch.segments})


def test_baked_motion_equals_reused_playback(plan, scene):
    """The reused form (timeline frames by clip times, root placement by held keys) shows the baked motion."""
    t = np.arange(scene.frames)
    for c in plan.characters:
        tl = plan.timelines[c.timeline]
        rot_all, tr_all = tl.arrays()
        idx = c.frame_map(scene.frames)[0]
        _, local = forward_kinematics(tl.skeleton, rot_all[idx], tr_all[idx])  # normalized: identity placement
        times, degrees, offsets = c.placement_keys()
        assert times[0] == 0.0 and (np.diff(times) >= 0).all()
        k = _held(times, t)
        yaw = np.radians(degrees[k])
        placed = np.stack([turn_and_move(local[f], yaw[f], offsets[k[f]]) for f in range(scene.frames)])
        assert np.abs(placed - _baked_world(plan, c)).max() < 1e-9, c.name


def test_junction_blend_starts_at_the_previous_pose_and_ends_on_the_next_unit(lib, scene):
    plan = plan_playback(scene, lib, plant_feet=False)  # the blend alone (planted feet: test_planted_feet)
    c = plan.characters[2]
    tl = plan.timelines[c.timeline]
    assert len(c.jumps) == 1 and c.jumps[0] > 0.05
    assert c.jumps_blended[0] < 0.25 * c.jumps[0]
    blends = [r for r in tl.runs if r.blend and r.name.startswith("blend_pop_")]
    assert len(blends) == 1 and blends[0].name == "blend_pop_1" and blends[0].num_frames == 6
    assert plan.blend_count == 3  # and the two junctions of "cut"
    assert [(p.start, p.count) for p in c.pieces] == [(0, 7), (7, 6), (13, 40)]
    assert c.pieces[1].frame == blends[0].offset
    got = _baked_world(plan, c)
    raw = _reference_world(lib, scene.characters[2], scene.frames)
    assert np.abs(got[:7] - raw[:7]).max() < 1e-9  # before the junction: untouched
    step = np.linalg.norm(got[7] - got[6], axis=-1).max()
    assert step < 0.25 * np.linalg.norm(raw[7] - raw[6], axis=-1).max()  # first blend frame: near the previous pose
    assert np.abs(got[13:] - raw[13:]).max() < 1e-9  # after the blend: the next unit exactly
    # The offset fades monotonically: each blend frame is closer to the unblended unit than the one before.
    gap = np.linalg.norm(got[7:13] - raw[7:13], axis=-1).max(axis=1)
    assert (np.diff(gap) < 0).all()
    # Blends off: the pop stays and no blend run is made.
    off = plan_playback(Scene(lib.fps, 40, [_pop()], []), lib, blend_frames=0)
    assert off.blend_count == 0 and off.characters[0].jumps == off.characters[0].jumps_blended


def test_blend_longer_than_a_held_segment_fades_over_the_hold(lib):
    ch = SceneCharacter("h", [Segment("builtin_jab", 0, 0.0, 0.0, 0.0, count=7),
                              Segment("builtin_idle", 7, 0.0, 0.0, 0.0, first=10, count=2),
                              Segment("builtin_walk", 20, 0.0, 0.0, 0.0)])
    plan = plan_playback(Scene(lib.fps, 60, [ch], []), lib, tolerance=1e9)  # no blend: the reference pieces
    blended = plan_playback(Scene(lib.fps, 60, [ch], []), lib, blend_frames=6, plant_feet=False)
    c = blended.characters[0]
    second = [p for p in c.pieces if p.start == 7]
    # the blend spans 2 played frames and 4 held ones, then holds its last frame up to the next segment
    assert len(second) == 1 and second[0].count == 6 and second[0].until == 19
    assert plan.blend_count == 0 and blended.blend_count >= 1


def test_bake_scene_matches_the_plan(lib, plan, scene):
    baked = bake_scene(scene, lib)
    assert list(baked) == [c.name for c in scene.characters]
    for c in plan.characters:
        sk, rot, tr = baked[c.name]
        tl = plan.timelines[c.timeline]
        assert sk is tl.skeleton and rot.shape == (scene.frames, sk.num_joints, 4)
        ref = bake_character(c, tl, scene.frames)
        assert np.array_equal(rot, ref[0]) and np.array_equal(tr, ref[1])
        # only the roots carry the placement: every other joint plays the timeline's local pose
        others = np.setdiff1d(np.arange(sk.num_joints), root_joints(sk))
        idx = c.frame_map(scene.frames)[0]
        assert np.array_equal(rot[:, others], tl.arrays()[0][idx][:, others])


def test_keys_name_the_blend_runs(lib):
    plan = plan_playback(Scene(lib.fps, 40, [_pop()], []), lib, keys=["Pop_0"], plant_feet=False)
    assert plan.characters[0].key == "Pop_0"
    assert [r.name for r in plan.timelines[0].runs if r.blend] == ["blend_Pop_0_1"]
    slid = plan_playback(Scene(lib.fps, 90, [_slide()], []), lib, keys=["Slide_0"])
    assert [r.name for r in slid.timelines[0].runs if r.feet] == ["feet_Slide_0_1"]


def _slide() -> SceneCharacter:
    """Standing, then standing again 0.18 m away and turned: the blend moves the root under planted feet,
    then a walk off (the plants end)."""
    return SceneCharacter("slide", [Segment("builtin_idle", 0, 0.0, 0.0, 0.0),
                                    Segment("builtin_idle", 30, 0.15, 0.1, 0.2),
                                    Segment("builtin_walk", 76, 0.15, 0.1, 0.2)])


def _feet_world(plan, c) -> tuple[np.ndarray, list[list[int]]]:
    from usdinteract.motion.plants import foot_sides

    return _baked_world(plan, c), list(foot_sides(plan.timelines[c.timeline].skeleton).values())


def test_planted_feet_stay_put_through_a_placement_blend(lib):
    from usdinteract.actions.skating import skating_counts

    scene = Scene(lib.fps, 130, [_slide()], [])
    off = plan_playback(scene, lib, plant_feet=False)
    on = plan_playback(scene, lib)
    w_off, feet = _feet_world(off, off.characters[0])
    w_on, _ = _feet_world(on, on.characters[0])
    ankles = [js[0] for js in feet]
    slid = np.linalg.norm(w_off[29:70, ankles] - w_off[29, ankles], axis=-1).max()
    held = np.linalg.norm(w_on[29:70, ankles] - w_on[29, ankles], axis=-1).max()
    assert slid > 0.1 and held < 0.003, (slid, held)
    assert skating_counts(w_on, lib.fps, feet)[0] < skating_counts(w_off, lib.fps, feet)[0]
    assert np.abs(w_on[:29] - w_off[:29]).max() < 1e-9  # before the junction nothing changes
    # nothing pops: the feet catch up with the moved body over the walk's swings (footplants.FADE_STEP a
    # frame on average), so no joint moves much faster than the walk's own swing foot does
    fastest = max(np.linalg.norm(np.diff(lib.unit_motion(lib.unit(u)).positions, axis=0), axis=-1).max()
                  for u in ("builtin_idle", "builtin_walk"))
    assert np.linalg.norm(np.diff(w_on, axis=0), axis=-1).max() <= 1.35 * fastest
    # the walk's swings take the feet back to where the units place them (what is left is held at its end)
    at_plant = np.linalg.norm(w_on[60, ankles] - w_off[60, ankles], axis=-1).max()
    at_end = np.linalg.norm(w_on[-1, ankles] - w_off[-1, ankles], axis=-1).max()
    assert at_plant > 0.1 and at_end < 0.5 * at_plant, (at_plant, at_end)
    # the reused form (timeline frames by clip times, placement keys) shows the same
    c = on.characters[0]
    tl = on.timelines[c.timeline]
    rot_all, tr_all = tl.arrays()
    idx = c.frame_map(scene.frames)[0]
    _, local = forward_kinematics(tl.skeleton, rot_all[idx], tr_all[idx])
    times, degrees, offsets = c.placement_keys()
    k = _held(times, np.arange(scene.frames))
    placed = np.stack([turn_and_move(local[f], np.radians(degrees[k[f]]), offsets[k[f]])
                       for f in range(scene.frames)])
    assert np.abs(placed - w_on).max() < 1e-9
    assert on.feet_count == 1 and on.blend_count == 0 and off.blend_count == 1  # the blend run is re-solved


def test_bad_scenes_are_refused(lib):
    seg = Segment("builtin_idle", 0, 0.0, 0.0, 0.0)
    cases = [
        (Scene(30.0, 10, [SceneCharacter("a", [Segment("nope", 0, 0.0, 0.0, 0.0)])], []), "not in library"),
        (Scene(30.0, 10, [SceneCharacter("a", [seg]), SceneCharacter("a", [seg])], []), "unique"),
        (Scene(30.0, 10, [SceneCharacter("a", [])], []), "no segments"),
        (Scene(30.0, 10, [SceneCharacter("a", [Segment("builtin_idle", 0, 0.0, 0.0, 0.0, first=99)])], []),
         "outside"),
        (Scene(30.0, 10, [SceneCharacter("a", [Segment("builtin_idle", 0, 0.0, 0.0, 0.0, count=99)])], []),
         "uses frames"),
        (Scene(30.0, 10, [SceneCharacter("a", [Segment("builtin_idle", 20, 0.0, 0.0, 0.0)])], []), "no segment inside"),
    ]
    for sc, msg in cases:
        with pytest.raises(UsdInteractError, match=msg):
            plan_playback(sc, lib)
    with pytest.raises(UsdInteractError, match="keys"):
        plan_playback(Scene(30.0, 10, [SceneCharacter("a", [seg])], []), lib, keys=["a", "b"])


def test_body_mesh_is_boxes_around_the_bind_pose(lib):
    sk = lib.unit_motion(lib.units[0]).skeleton
    pts, counts, faces, joints = body_mesh(sk)
    boxes = pts.reshape(-1, 8, 3)
    assert (counts == 4).all() and counts.sum() == len(faces) and faces.max() == len(pts) - 1
    assert len(joints) == len(pts) and (joints.reshape(-1, 8) == joints[::8, None]).all()
    _, rest = forward_kinematics(sk, sk.rest_rotations[None], sk.rest_translations[None])
    # each box's first ring is centred on the bind position of the joint it is bound to
    assert np.abs(boxes[:, :4].mean(axis=1) - rest[0][joints[::8]]).max() < 1e-9


def test_characters_planned_together_play_as_each_planned_alone(small_scene_object, builtin_lib):
    """The planner solves every character's blends and planted feet at once (characters x frames); the rows
    stay independent: each character's motion is the one it gets planned alone."""
    scene = small_scene_object
    together = plan_playback(scene, builtin_lib)
    assert together.feet_count > 0 and together.blend_count + together.feet_count > len(scene.characters) // 2
    for c in together.characters:
        ch = next(x for x in scene.characters if x.name == c.name)
        alone = plan_playback(Scene(scene.fps, scene.frames, [ch], []), builtin_lib)
        a, b = _baked_world(together, c), _baked_world(alone, alone.characters[0])
        assert np.abs(a - b).max() < 1e-9, c.name
        assert c.jumps_blended == pytest.approx(alone.characters[0].jumps_blended, abs=1e-12)
