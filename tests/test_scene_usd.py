"""The layered scene stage: both forms read back through UsdSkel to the project's own baking."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd

from usdinteract.actions.build import library_from_builtin
from usdinteract.compose.scene import Scene, SceneCharacter, SceneEvent, Segment
from usdinteract.motion.clip import yaw_rotation
from usdinteract.patches.bake import bake_patch, place_clip
from usdinteract.patches.generate import generate_patches
from usdinteract.patches.patterns import read_patterns
from usdinteract.usd.library_io import write_library
from usdinteract.usd.patches_io import write_patches
from usdinteract.usd.scene_io import layer_files, read_scene_characters, scene_layer_path, write_scene
from usdinteract.usd.validate import check_stage, format_issues

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def lib():
    return library_from_builtin()


@pytest.fixture(scope="module")
def lib_stage(lib, tmp_path_factory):
    pats = read_patterns(ROOT / "examples" / "builtin" / "patterns.toml", set(lib.labels()))
    patches = generate_patches(lib, pats[:2], top_k=1, workers=1, progress=False)
    path = tmp_path_factory.mktemp("lib") / "LIB.usda"
    write_library(lib, path)
    write_patches(path, lib, patches)
    return path, patches


def _end_placement(lib, seg: Segment) -> tuple[float, float, float]:
    """Where a placed segment ends (root x, z, heading): the next one continues from there."""
    clip = place_clip(lib.unit_motion(lib.unit(seg.unit)), seg.x, seg.z, seg.yaw)
    g, h = clip.root_positions()[-1], clip.headings()[-1]
    return float(g[0]), float(g[2]), float(h)


def _chain(lib, name, units, start, x, z, yaw, gap=0, patch=None):
    segs, t = [], start
    for u in units:
        seg = Segment(u, t, x, z, yaw, patch=patch)
        segs.append(seg)
        x, z, yaw = _end_placement(lib, seg)
        t += lib.unit(u).end - lib.unit(u).start + 1 + gap
    return SceneCharacter(name, segs), t


def _patch_scene(lib, patches, frames=160):
    """Two characters play patch 0 (placed at a world spot) after some idling; a third walks a loop."""
    p = patches[0]
    wx, wz, wyaw = 1.5, -2.0, 0.7
    ry = yaw_rotation(wyaw)
    fps = lib.fps
    ev_start = 50  # after the 46-frame idle: it ends in stance, as the patch units start
    chars = []
    for actor, name in zip(p.actors, ("alice", "bob"), strict=True):
        x, z, h = p.placement(actor.char)
        gx, _, gz = ry.apply([[x, 0.0, z]])[0] + [wx, 0.0, wz]
        segs = [Segment("builtin_idle", 0, float(gx), float(gz), h + wyaw)]
        for u, st in zip(actor.units, actor.start_times, strict=True):
            segs.append(Segment(u, ev_start + int(round(st * fps)), float(gx), float(gz), h + wyaw, patch=p.name))
        chars.append(SceneCharacter(name, segs))
    walker, _ = _chain(lib, "carol", ["builtin_walk", "builtin_turn_left", "builtin_walk", "builtin_jab",
                                      "builtin_walk"], 3, -3.0, 2.0, 1.2, gap=2)
    walker.enter = 3
    chars.append(walker)
    end = ev_start + int(round(p.duration * fps))
    return Scene(fps=fps, frames=frames, characters=chars, events=[SceneEvent(p.name, ("alice", "bob"), ev_start, end)])


def _reference(lib, ch: SceneCharacter, frames: int) -> np.ndarray:
    """Independent baking: each segment placed by place_clip, held between segments and before the first."""
    segs = sorted(ch.segments, key=lambda s: s.start)
    placed = [place_clip(lib.unit_motion(lib.unit(s.unit)), s.x, s.z, s.yaw).positions for s in segs]
    out = np.empty((frames, placed[0].shape[1], 3))
    for t in range(frames):
        k = max([i for i, s in enumerate(segs) if s.start <= t], default=0)
        out[t] = placed[k][int(np.clip(t - segs[k].start, 0, len(placed[k]) - 1))]
    return out


@pytest.fixture(scope="module")
def written(lib, lib_stage, tmp_path_factory):
    lib_path, patches = lib_stage
    scene = _patch_scene(lib, patches)
    d = tmp_path_factory.mktemp("scene")
    reused = write_scene(scene, lib, d / "reused" / "SCENE.usda", library_path=lib_path)
    baked = write_scene(scene, lib, d / "baked" / "SCENE.usda", library_path=lib_path, reuse=False)
    return scene, reused, baked


def test_both_forms_match_the_project_baking(lib, lib_stage, written):
    scene, reused, baked = written
    got_r = read_scene_characters(reused.root)
    got_b = read_scene_characters(baked.root)
    assert sorted(got_r) == sorted(got_b) == ["alice", "bob", "carol"]
    for ch in scene.characters:
        ref = _reference(lib, ch, scene.frames)
        assert np.abs(got_r[ch.name] - ref).max() < 1e-3, ch.name
        assert np.abs(got_b[ch.name] - ref).max() < 1e-3, ch.name
    # During the event each actor, from its own unit start on, moves exactly as the patch bakes it.
    p = lib_stage[1][0]
    ev = scene.events[0]
    ry, off = yaw_rotation(0.7), np.array([1.5, 0.0, -2.0])
    for clip, actor, name in zip(bake_patch(lib, p), p.actors, ("alice", "bob"), strict=True):
        first = int(round(actor.start_times[0] * lib.fps))
        world = ry.apply(clip.positions.reshape(-1, 3)).reshape(clip.positions.shape) + off
        n = min(clip.num_frames, scene.frames - ev.start)
        span = np.arange(first, n)
        assert np.abs(got_r[name][ev.start + span] - world[span]).max() < 1e-3
    # Built-in units meet in identical poses: no junction needs a blend clip.
    assert reused.blends == 0 and reused.max_junction_jump < 0.01


def test_reused_form_is_smaller_for_long_shots(lib, tmp_path):
    chars = []
    for i in range(6):
        units = ["builtin_walk", "builtin_jab", "builtin_idle", "builtin_turn_right", "builtin_straight"] * 8
        ch, _ = _chain(lib, f"c{i}", units, 0, 2.0 * i, 0.0, 0.3 * i)
        chars.append(ch)
    scene = Scene(fps=30.0, frames=900, characters=chars, events=[])
    rep = write_scene(scene, lib, tmp_path / "SCENE.usda", measure_other_form=True)
    assert rep.baked_size_method == "written"
    print(f"reused {rep.bytes_reused} B, baked {rep.bytes_baked} B, ratio {rep.size_ratio:.1f}")
    assert rep.bytes_reused == rep.bytes_written == sum(p.stat().st_size for p in layer_files(rep.root))
    assert rep.size_ratio > 5.0
    assert rep.size_summary().startswith(f"{rep.bytes_reused / 1e6:.2f} MB reused vs ")
    # The extrapolated estimate agrees with the written baked size.
    est = write_scene(scene, lib, tmp_path / "b" / "SCENE.usda", baked_size="extrapolate", measure_other_form=True)
    assert abs(est.bytes_baked - rep.bytes_baked) / rep.bytes_baked < 0.02
    # Unless asked, the other form is not built: its size is unknown, the written layers are the same.
    plain = write_scene(scene, lib, tmp_path / "c" / "SCENE.usda")
    assert plain.bytes_baked is None and plain.baked_size_method is None and plain.size_ratio is None
    assert plain.bytes_reused == rep.bytes_reused and plain.seconds_other_form < rep.seconds_other_form
    assert plain.size_summary() == f"{rep.bytes_reused / 1e6:.2f} MB reused"
    assert ({p.name: p.read_bytes() for p in layer_files(plain.root)}
            == {p.name: p.read_bytes() for p in layer_files(rep.root)})


def test_layers_are_byte_identical_on_rewrite(lib, lib_stage, written, tmp_path):
    scene, reused, _ = written
    first = {p.name: p.read_bytes() for p in layer_files(reused.root)}
    again = write_scene(scene, lib, reused.root, library_path=lib_stage[0])
    assert {p.name: p.read_bytes() for p in layer_files(again.root)} == first
    assert len(first) == 7
    for p in layer_files(reused.root):
        if p.suffix == ".usda":
            assert str(tmp_path.parent) not in p.read_text()  # relative asset paths only


def test_check_stage_has_no_errors(written):
    _, reused, baked = written
    for rep in (reused, baked):
        issues = check_stage(rep.root)
        assert not [i for i in issues if i.is_error], format_issues(issues)


def test_scene_invariants_catch_a_bad_event(written, tmp_path):
    _, reused, _ = written
    for p in layer_files(reused.root):
        (tmp_path / p.name).write_bytes(p.read_bytes())
    ev_layer = Sdf.Layer.FindOrOpen(str(scene_layer_path(tmp_path / "SCENE.usda", "events")))
    # The library sits next to the original scene: re-anchor its reference for the copy.
    lib_spec = ev_layer.GetPrimAtPath("/Scene/Library")
    old = lib_spec.referenceList.prependedItems[0]
    target = (reused.root.parent / old.assetPath).resolve()
    lib_spec.referenceList.prependedItems = [Sdf.Reference(str(target), old.primPath)]
    ev = next(iter(ev_layer.GetPrimAtPath("/Scene/Events").nameChildren))
    ev.attributes["startTime"].default = 120.0
    ev.attributes["endTime"].default = 500.0
    ev.relationships["characters"].targetPathList.explicitItems = [Sdf.Path("/Scene/Characters/alice"),
                                                                   Sdf.Path("/Scene/Characters/nobody")]
    ev_layer.Save()
    issues = [i for i in check_stage(tmp_path / "SCENE.usda") if i.is_error]
    text = format_issues(issues)
    assert "outside the stage's" in text and "nobody" in text and "EventNotPlayed" not in text
    assert "starts segments of patch" in text  # alice's patch units start before frame 120


def test_events_agree_with_the_animation(lib, written):
    """At each event the characters' value clips play units of the patch's actors (read from the library)."""
    scene, reused, _ = written
    stage = Usd.Stage.Open(str(reused.root))
    units = Sdf.Layer.FindOrOpen(str(scene_layer_path(reused.root, "units")))
    spec = units.GetPrimAtPath("/Units/Anim_0")
    names = list(spec.attributes["usdinteract:sourceNames"].default)
    offsets = np.array(spec.attributes["usdinteract:sourceOffsets"].default)
    events = [p for p in stage.Traverse() if p.GetTypeName() == "UsdInteractInteractionEvent"]
    assert len(events) == len(scene.events) == 1
    for ev in events:
        patch = stage.GetPrimAtPath(ev.GetRelationship("patch").GetTargets()[0])
        t0, t1 = ev.GetAttribute("startTime").Get(), ev.GetAttribute("endTime").Get()
        assert 0 <= t0 <= t1 <= stage.GetEndTimeCode()
        for k, cpath in enumerate(ev.GetRelationship("characters").GetTargets()):
            actor = patch.GetChild(f"Actor{k + 1}")
            want = {str(stage.GetPrimAtPath(u).GetAttribute("usdinteract:name").Get())
                    for u in actor.GetRelationship("units").GetTargets()}
            anim = stage.GetPrimAtPath(stage.GetPrimAtPath(cpath).GetRelationship("skel:animationSource")
                                       .GetTargets()[0])
            times = np.array(anim.GetMetadata("clips")["default"]["times"])
            starts = np.array(anim.GetAttribute("usdinteract:segmentStarts").Get())
            patches = list(anim.GetAttribute("usdinteract:segmentPatches").Get())
            mine = [s for s, p in zip(starts, patches, strict=True) if p == ev.GetAttribute("usdinteract:patchName").Get()]
            assert mine and all(t0 <= s <= t1 for s in mine)
            for s in mine:  # the clip time at the segment's start frame falls in a unit of the patch
                row = np.nonzero(times[:, 0] == s)[0][-1]
                clip_t = times[row, 1]
                unit = names[int(np.searchsorted(offsets, clip_t, side="right")) - 1]
                assert unit in want, (cpath, unit, want)


def test_opens_without_the_schema_plugin(written):
    _, reused, _ = written
    code = (
        "import json, sys\n"
        "from pxr import Usd, UsdGeom\n"
        "st = Usd.Stage.Open(sys.argv[1])\n"
        "evs = [p for p in st.Traverse() if p.GetTypeName() == 'UsdInteractInteractionEvent']\n"
        "print(json.dumps({'events': len(evs), 'scope': all(p.IsA(UsdGeom.Scope) for p in evs),\n"
        "  'mod': 'usdinteract' in sys.modules, 'skel': st.GetPrimAtPath('/Scene/Characters/alice/Skel')"
        ".IsValid()}))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PXR_PLUGINPATH_NAME"}
    out = subprocess.run([sys.executable, "-c", code, str(reused.root)], capture_output=True, text=True, env=env,
                         cwd="/", check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {"events": 1, "scope": True, "mod": False,
                                                              "skel": True}


def test_junction_pop_gets_a_blend_clip(lib, tmp_path):
    # A jab cut mid-way, then an idle from stance: a real pop that the writer blends in both forms.
    a = SceneCharacter("a", [Segment("builtin_jab", 0, 0.0, 0.0, 0.0, count=7), Segment("builtin_idle", 7, 0.0, 0.0, 0.0)])
    scene = Scene(fps=30.0, frames=40, characters=[a], events=[])
    rep_r = write_scene(scene, lib, tmp_path / "r" / "SCENE.usda")
    rep_b = write_scene(scene, lib, tmp_path / "b" / "SCENE.usda", reuse=False)
    assert rep_r.blends == 1 and rep_r.max_junction_jump > 0.05
    assert rep_b.bytes_reused is None and rep_b.baked_size_method == "written"  # the baked form, as written
    assert rep_b.size_summary() == f"{rep_b.bytes_baked / 1e6:.2f} MB baked"
    assert rep_r.max_junction_jump_blended < 0.25 * rep_r.max_junction_jump
    pr, pb = read_scene_characters(rep_r.root)["a"], read_scene_characters(rep_b.root)["a"]
    assert np.abs(pr - pb).max() < 1e-3
    raw = _reference(lib, a, scene.frames)
    step_raw = np.linalg.norm(raw[7] - raw[6], axis=-1).max()
    step = np.linalg.norm(pr[7] - pr[6], axis=-1).max()
    assert step < 0.25 * step_raw
    assert np.abs(pr[14:] - raw[14:]).max() < 1e-3  # the blend has faded out after 6 frames
    assert not [i for i in check_stage(rep_r.root) if i.is_error]


def test_preview_renders_the_scene(written, tmp_path):
    from usdinteract.preview import render_preview

    _, reused, _ = written
    res = render_preview(reused.root, tmp_path / "frames", frames=(50, 52), size=(96, 64), progress=False)
    pngs = sorted((tmp_path / "frames").glob("frame_*.png"))
    assert len(pngs) == 3
    assert res is not None
