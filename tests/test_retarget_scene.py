"""Retargeting a composed scene onto studio character assets: ``usdinteract retarget`` and its stage."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers import assert_valid_stage
from pxr import Usd, UsdGeom, UsdShade, UsdSkel
from retarget_assets import studio_skeleton, write_asset

from usdinteract import api
from usdinteract.actions.skating import foot_joints, skating_counts
from usdinteract.errors import UsdInteractError
from usdinteract.ground import TORSO_RADIUS, segment_distance
from usdinteract.retarget.strikes import STRIKE_WINDOW


@pytest.fixture(scope="module")
def source_skeleton(builtin_lib):
    return next(iter(builtin_lib.clips.values())).skeleton


@pytest.fixture(scope="module")
def assets(tmp_path_factory, source_skeleton):
    """An Unreal-named 1.1x rig (Y up, metres) and a Mixamo-named 0.9x rig with 1.15x legs (Z up, centimetres),
    both in a T-pose with bone-aligned joint frames and a rigidly skinned box mesh."""
    d = tmp_path_factory.mktemp("assets")
    big = write_asset(d / "brute.usda", studio_skeleton(source_skeleton, "unreal", 1.1), root="/Brute")
    small = write_asset(d / "scout.usda", studio_skeleton(source_skeleton, "mixamo", 0.9, legs=1.15), z_up=True,
                        meters_per_unit=0.01, root="/Scout")
    return big, small


@pytest.fixture(scope="module")
def retargeted(tmp_path_factory, small_scene, assets):
    out = tmp_path_factory.mktemp("retargeted") / "new" / "SCENE.usda"
    big, small = assets
    res = api.retarget(small_scene, out, character=[f"{big}=3", f"{small}:/Scout=1"], height_range=(0.92, 1.08))
    return out, res


def _stage_joints(path, key):
    stage = Usd.Stage.Open(str(path))
    prim = stage.GetPrimAtPath(f"/Scene/Characters/{key}")
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(prim), Usd.PrimDefaultPredicate)
    skel = next(p for p in Usd.PrimRange(prim) if p.IsA(UsdSkel.Skeleton))
    q = cache.GetSkelQuery(UsdSkel.Skeleton(skel))
    xf = UsdGeom.XformCache()
    frames = np.arange(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)
    out = np.empty((len(frames), len(q.GetJointOrder()), 3))
    for i, t in enumerate(frames):
        xf.SetTime(Usd.TimeCode(float(t)))
        m = np.asarray(q.ComputeJointSkelTransforms(Usd.TimeCode(float(t)))) @ np.asarray(
            xf.GetLocalToWorldTransform(skel))
        out[i] = m[:, 3, :3]
    names = [str(j).rsplit("/", 1)[-1] for j in q.GetJointOrder()]
    return out * UsdGeom.GetStageMetersPerUnit(stage), names, prim


def test_retargeted_stage_is_valid_and_references_the_assets(retargeted, small_scene, assets):
    out, res = retargeted
    assert_valid_stage(out)
    rep = res.report
    assert rep.characters == 12
    assert sorted(rep.per_asset.values()) == [3, 9]  # weights 3:1 over 12 characters
    lo, hi = rep.heights
    assert 0.92 <= lo < hi <= 1.08
    layout = (out.parent / "SCENE_layout.usda").read_text()
    assert "brute.usda" in layout and "scout.usda" in layout
    assert "def Mesh" not in layout and "points" not in layout  # the assets are referenced, not copied
    root = (out.parent / "SCENE.usda").read_text()
    assert "SCENE_events.usda" in root and "../" in root  # the original's events, by relative path
    assert not (out.parent / "SCENE_character.usda").exists()


def test_original_scene_untouched(tmp_path, small_scene, assets):
    before = {p.name: p.read_bytes() for p in small_scene.parent.iterdir() if p.is_file()}
    api.retarget(small_scene, tmp_path / "a" / "SCENE.usda", character=[str(assets[0])])
    after = {p.name: p.read_bytes() for p in small_scene.parent.iterdir() if p.is_file()}
    assert before == after


def test_one_animation_per_character_on_the_asset_joint_order(retargeted, assets):
    out, _ = retargeted
    stage = Usd.Stage.Open(str(out))
    anims = [p for p in stage.GetPrimAtPath("/Scene/Animations").GetChildren()]
    assert len(anims) == 12
    joint_sets = {tuple(a.GetAttribute("joints").Get()) for a in anims}
    assert len(joint_sets) == 2
    for a in assets:
        st = Usd.Stage.Open(str(a))
        skel = st.GetDefaultPrim().GetChild("Skeleton")
        assert tuple(skel.GetAttribute("joints").Get()) in joint_sets


def test_effectors_follow_the_source_and_feet_do_not_skate(retargeted, small_scene, builtin_lib):
    out, res = retargeted
    src = {}
    from usdinteract.usd.retarget_io import read_scene_sources

    sources = read_scene_sources(small_scene)
    for c in sources.characters:
        src[c.key] = c
    fps = sources.fps
    s_skate = s_contact = t_skate = t_contact = 0
    for key, c in list(src.items())[:6]:
        pos, names, prim = _stage_joints(out, key)
        m = res.retargeted.motions[key]
        sk = m.skeleton
        tp = m.world()[1]
        np.testing.assert_allclose(pos, tp, atol=2e-3)  # the stage plays what the retargeter computed
        from usdinteract.motion.fk import forward_kinematics

        _, sp = forward_kinematics(c.skeleton, c.rotations, c.translations)
        hs, ht = sp[:, c.skeleton.roles["hips"]], pos[:, sk.roles["hips"]]
        np.testing.assert_allclose(ht[:, [0, 2]], hs[:, [0, 2]], atol=2e-3)
        i = [ch.key for ch in sources.characters].index(key)
        size = (1.1, 0.9)[int(res.assignment[i])] * res.heights[i]  # the rigs' upper-body scale, times the height
        # head and elbows relative to the hips: the source's scaled by the body size, away from the strikes' IK
        free = np.ones(len(pos), dtype=bool)
        for hit in res.retargeted.contacts:
            if hit.attacker == c.name:
                free[max(hit.frame - STRIKE_WINDOW, 0):hit.frame + STRIKE_WINDOW + 1] = False
        for role in ("head", "l_elbow", "r_elbow"):
            err = np.linalg.norm((pos[:, sk.roles[role]] - ht) - size * (sp[:, c.skeleton.roles[role]] - hs), axis=-1)
            assert err[free].max() < 1e-3, (key, role, err[free].max())
        a, b = skating_counts(sp, fps, foot_joints(c.skeleton))
        s_skate, s_contact = s_skate + a, s_contact + b
        a, b = skating_counts(pos, fps, foot_joints(sk))
        t_skate, t_contact = t_skate + a, t_contact + b
    assert t_skate / max(t_contact, 1) <= 1.1 * s_skate / max(s_contact, 1) + 1e-9


def test_strikes_land_at_key_frames(retargeted):
    _, res = retargeted
    contacts = res.retargeted.contacts
    assert contacts, "the small scene has attacks"
    before = np.array([abs(c.before - c.expected) for c in contacts])
    after = np.array([abs(c.after - c.expected) for c in contacts])
    assert np.median(after) < 0.01
    assert np.mean(after) <= np.mean(before)


def test_no_torso_penetration_with_body_sizes(retargeted, small_scene):
    """Hips-neck capsules of the retargeted characters, each its own radius (the library's times its size)."""
    out, res = retargeted
    keys = list(res.retargeted.motions)
    hips, neck, radius = [], [], []
    for key in keys:
        m = res.retargeted.motions[key]
        tp = m.world()[1]
        hips.append(tp[:, m.skeleton.roles["hips"]])
        neck.append(tp[:, m.skeleton.roles["neck"]])
        radius.append(TORSO_RADIUS * res.retargeted.sizes[key])  # the small scene keys its characters by name
    worst = np.inf
    for i in range(len(keys)):
        for j in range(i + 1, len(keys)):
            d = segment_distance(hips[i], neck[i], hips[j], neck[j]) - (radius[i] + radius[j])
            worst = min(worst, float(d.min()))
    assert worst >= -1e-4, worst


def test_look_variant_switches_the_material(retargeted):
    out, _ = retargeted
    stage = Usd.Stage.Open(str(out))
    prim = stage.GetPrimAtPath("/Scene/Characters").GetChildren()[0]
    vs = prim.GetVariantSets().GetVariantSet("look")
    names = vs.GetVariantNames()
    assert "asset" in names and "Color_00" in names and len(names) >= 13
    mesh = next(p for p in Usd.PrimRange(prim) if p.IsA(UsdGeom.Mesh))

    def bound():
        return str(UsdShade.MaterialBindingAPI(mesh).ComputeBoundMaterial()[0].GetPath())

    first = bound()
    assert first.startswith("/Scene/Looks/Color_")
    vs.SetVariantSelection("Color_05")
    assert bound() == "/Scene/Looks/Color_05"
    vs.SetVariantSelection("asset")
    assert "/Materials/Skin" in bound()


@pytest.mark.parametrize("case", ["no_skelroot", "no_mesh", "no_roles", "weight", "role_map", "overwrite"])
def test_bad_assets_one_line_errors_nothing_written(tmp_path, small_scene, source_skeleton, case):
    from usdinteract.motion.skeleton import Skeleton

    out = tmp_path / "out" / "SCENE.usda"
    sk = studio_skeleton(source_skeleton, "unreal", 1.0)
    spec, roles, needle = None, None, None
    if case == "no_skelroot":
        spec = str(write_asset(tmp_path / "x.usda", sk, skel_root=False))
        needle = "no SkelRoot"
    elif case == "no_mesh":
        spec = str(write_asset(tmp_path / "x.usda", sk, mesh=False))
        needle = "no skinned Mesh"
    elif case == "no_roles":
        # a tail of eight bones: no names nor limbs to find roles in
        blob = Skeleton([f"tail_{i}" for i in range(8)], np.arange(-1, 7), np.tile([0.0, 0.0, 0.1], (8, 1)),
                        roles={"hips": 0})
        spec = str(write_asset(tmp_path / "x.usda", blob))
        needle = "roles not found"
    elif case == "weight":
        spec = f"{write_asset(tmp_path / 'x.usda', sk)}=0"
        needle = "weight must be a positive number"
    elif case == "role_map":
        spec = str(write_asset(tmp_path / "x.usda", sk))
        roles = tmp_path / "roles.toml"
        roles.write_text('l_hand = "hand_left"\n')
        needle = "no joint 'hand_left'"
    elif case == "overwrite":
        spec = str(write_asset(tmp_path / "x.usda", sk))
        out = small_scene.parent / "SCENE_layout.usda"
        out = out.with_name("SCENE.usda")
        needle = "would overwrite"
    with pytest.raises(UsdInteractError) as err:
        api.retarget(small_scene, out, character=[spec], roles=roles)
    msg = str(err.value)
    assert "\n" not in msg and needle in msg, msg
    if case != "overwrite":
        assert "x.usda" in msg or "roles.toml" in msg, msg
        assert not out.parent.exists() or not any(out.parent.iterdir())


def test_compose_with_characters(tmp_path, builtin_connected, assets):
    """``compose --character A=2 --character B --height-range``: a valid stage of the assets, no box bodies."""
    big, small = assets
    out = tmp_path / "c" / "SCENE.usda"
    res = api.compose(builtin_connected, out, characters=6, seconds=3.0, seed=1, progress=False,
                      character=[f"{big}=2", f"{small}:/Scout"], height_range="0.95,1.05")
    assert_valid_stage(out)
    assert sorted(p.name for p in out.parent.iterdir()) == ["SCENE.usda", "SCENE_anim.usdc", "SCENE_events.usda",
                                                            "SCENE_layout.usda", "SCENE_units.usdc",
                                                            "SCENE_units_manifest.usda"]
    assert sorted(res.retarget.report.per_asset.values()) == [2, 4]
    stage = Usd.Stage.Open(str(out))
    for prim in stage.GetPrimAtPath("/Scene/Characters").GetChildren():
        refs = prim.GetPrimStack()[-1].layer.identifier
        assert refs.endswith(("brute.usda", "scout.usda")), refs
    h = [prim.GetAttribute("usdinteract:height").Get() for prim in stage.GetPrimAtPath("/Scene/Characters").GetChildren()]
    assert 0.95 <= min(h) < max(h) <= 1.05


def test_compose_with_characters_shares_each_assets_units(tmp_path, builtin_connected, assets):
    """Value clips per asset: each asset's retargeted units are stored once (one clip prim per asset), every
    character's SkelAnimation only sequences its asset's clip (no samples of its own) and its root carries its
    placement and size; played through UsdSkel the joints are where the baked form (``reuse=False``) puts them,
    in a fraction of the bytes."""
    from pxr import Sdf

    from usdinteract.usd.retarget_io import stage_role_paths

    big, small = assets
    spec = dict(characters=8, seconds=4.0, seed=2, progress=False, character=[f"{big}=2", f"{small}:/Scout"],
                height_range="0.92,1.08")
    out = tmp_path / "clips" / "SCENE.usda"
    res = api.compose(builtin_connected, out, **spec)
    baked = tmp_path / "baked" / "SCENE.usda"
    ref = api.compose(builtin_connected, baked, reuse=False, **spec)
    assert res.retarget.report.reuse and not ref.retarget.report.reuse
    units = Sdf.Layer.FindOrOpen(str(out.parent / "SCENE_units.usdc"))
    clips = [c.name for c in units.GetPrimAtPath("/Units").nameChildren]
    assert clips == ["Asset_0", "Asset_1"]
    anim = Sdf.Layer.FindOrOpen(str(out.parent / "SCENE_anim.usdc"))
    assert not any(anim.ListTimeSamplesForPath(p.path.AppendProperty("rotations"))
                   for p in anim.GetPrimAtPath("/Scene/Animations").nameChildren)
    stage = Usd.Stage.Open(str(out))
    for prim in stage.GetPrimAtPath("/Scene/Characters").GetChildren():
        anim_prim = stage.GetPrimAtPath(f"/Scene/Animations/{prim.GetName()}")
        assert anim_prim.GetMetadata("clips")["default"]["primPath"] in ("/Units/Asset_0", "/Units/Asset_1")
        ops = [op.GetOpName() for op in UsdGeom.Xformable(prim).GetOrderedXformOps()]
        assert ops == ["xformOp:translate", "xformOp:rotateY", "xformOp:scale", "xformOp:transform"]
    a = stage_role_paths(out, ("hips", "head", "l_hand", "r_foot"))
    b = stage_role_paths(baked, ("hips", "head", "l_hand", "r_foot"))
    assert sorted(a) == sorted(b)
    worst = max(float(np.abs(a[n][0] - b[n][0]).max()) for n in a)
    assert worst < 0.005, worst                      # float32 and half-float root scales in both forms
    assert [c.after for c in res.retarget.retargeted.contacts] == pytest.approx(
        [c.after for c in ref.retarget.retargeted.contacts], abs=0.005)
    # the characters' own layer only sequences (the shared clips' bytes grow with the library, not the crowd)
    assert (out.parent / "SCENE_anim.usdc").stat().st_size < 0.1 * (baked.parent / "SCENE_anim.usdc").stat().st_size


def test_retarget_shares_each_assets_units(tmp_path, small_scene, assets):
    """``retarget`` of a value-clip scene without a height range reads the scene's playback back from its clips
    and writes the assets' clips the same way; joints where the baked form puts them."""
    from usdinteract.usd.retarget_io import stage_role_paths

    big, small = assets
    out = tmp_path / "clips" / "SCENE.usda"
    res = api.retarget(small_scene, out, character=[f"{big}=3", f"{small}:/Scout"])
    assert res.report.reuse and (out.parent / "SCENE_units.usdc").is_file()
    assert_valid_stage(out)
    # a height range of one height: the baked form of the same characters
    baked = tmp_path / "baked" / "SCENE.usda"
    ref = api.retarget(small_scene, baked, character=[f"{big}=3", f"{small}:/Scout"], height_range=(1.0, 1.0))
    assert not ref.report.reuse
    a = stage_role_paths(out, ("hips", "head", "r_hand", "l_foot"))
    b = stage_role_paths(baked, ("hips", "head", "r_hand", "l_foot"))
    assert sorted(a) == sorted(b)
    assert max(float(np.abs(a[n][0] - b[n][0]).max()) for n in a) < 0.005
    with_range = api.retarget(small_scene, tmp_path / "range" / "SCENE.usda", character=[str(big)],
                              height_range=(0.9, 1.1))
    assert not with_range.report.reuse         # heights against the composed strides: baked


def test_compose_bad_character_writes_nothing(tmp_path, builtin_connected, source_skeleton):
    bad = write_asset(tmp_path / "statue.usda", studio_skeleton(source_skeleton, "unreal", 1.0), mesh=False)
    out = tmp_path / "c" / "SCENE.usda"
    with pytest.raises(UsdInteractError, match=r"statue.usda <.*>: SkelRoot has no skinned Mesh"):
        api.compose(builtin_connected, out, characters=4, seconds=2.0, progress=False, character=[str(bad)])
    assert not out.parent.exists()
    good = write_asset(tmp_path / "hero.usda", studio_skeleton(source_skeleton, "unreal", 1.0))
    with pytest.raises(UsdInteractError, match="would overwrite the input"):
        api.compose(builtin_connected, good, characters=4, seconds=2.0, progress=False, character=[str(good)])


def test_written_stage_skates_no_more_than_the_library(retargeted, small_scene):
    """The project's own stage measure (the check's SceneSkating rule) on the retargeted stage: the assets'
    feet, found through the roles the layout records, slide at most 1.1x as often as the library's clips."""
    from usdinteract.usd.scene_quality import SKATING_RATIO, scene_skating

    out, _ = retargeted
    got = scene_skating(Usd.Stage.Open(str(out)))
    before = scene_skating(Usd.Stage.Open(str(small_scene)))
    assert got.scene[1] > 0.8 * before.scene[1]  # the assets' feet touch the ground about as often
    assert got.ratio is not None and got.ratio <= SKATING_RATIO, (got, before)


def test_same_inputs_same_bytes(tmp_path, small_scene, assets):
    big, small = assets
    outs = []
    for k in range(2):
        out = tmp_path / f"r{k}" / "SCENE.usda"
        api.retarget(small_scene, out, character=[f"{big}=2", str(small)], height_range="0.9,1.1", seed=4)
        outs.append({p.name: p.read_bytes() for p in out.parent.iterdir()})
    assert outs[0] == outs[1]


def test_cli_compose_and_retarget_with_characters(tmp_path, builtin_connected, small_scene, assets):
    """The CLI's compose --character and retarget say which form they wrote and list the layers that exist."""
    from click.testing import CliRunner

    from usdinteract.cli import main

    big, small = assets
    out = tmp_path / "c" / "SCENE.usda"
    res = CliRunner().invoke(main, ["compose", str(builtin_connected), "-o", str(out), "--characters", "4",
                                    "--seconds", "2", "--character", f"{big}=1", "--character", f"{small}:/Scout",
                                    "--height-range", "0.95,1.05"])
    assert res.exit_code == 0, res.output
    assert "value clips" in res.output
    listed = [Path(line.split()[-1]) for line in res.output.splitlines() if line.startswith("  ")]
    assert listed and all(p.is_file() for p in listed), res.output
    assert {p.name for p in listed} >= {"SCENE_units.usdc", "SCENE_events.usda", "SCENE_anim.usdc"}
    res = CliRunner().invoke(main, ["retarget", str(small_scene), "--character", str(big), "-o",
                                    str(tmp_path / "r" / "SCENE.usda")])
    assert res.exit_code == 0, res.output
    assert "value clips" in res.output
