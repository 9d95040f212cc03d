"""Preview graphics: the pictures show each character where USD says it is."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from usdinteract.errors import UsdInteractError
from usdinteract.preview import character_colors, contact_sheet, library_sheets, render_preview, sheet_layout
from usdinteract.preview.scene import read_scene
from usdinteract.preview.synthetic import add_character, write_crowd

SIZE = (320, 180)
PLACES = [((-1.5, 0.0, 0.0), np.pi / 2, 0.0), ((1.5, 0.0, 0.0), -np.pi / 2, 0.03), ((0.0, 0.0, -2.5), 0.0, 0.0)]


def _read(path: Path) -> np.ndarray:
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    px = np.asarray(inp.read_image(oiio.FLOAT))
    inp.close()
    return px


def _pxr_joints(stage_path: Path, time: float) -> list[np.ndarray]:
    """World joint positions per skeleton straight from UsdSkel (independent of the preview's reader)."""
    stage = Usd.Stage.Open(str(stage_path))
    cache = UsdSkel.Cache()
    for prim in stage.Traverse():
        if prim.IsA(UsdSkel.Root):
            cache.Populate(UsdSkel.Root(prim), Usd.PrimDefaultPredicate)
    xf = UsdGeom.XformCache(Usd.TimeCode(time))
    out = []
    for prim in stage.Traverse():
        if prim.IsA(UsdSkel.Skeleton):
            q = cache.GetSkelQuery(UsdSkel.Skeleton(prim))
            out.append(np.array([[m[3][0], m[3][1], m[3][2]] for m in q.ComputeJointWorldTransforms(xf)]))
    return out


def _project_box(cam, pts: np.ndarray, pad: float) -> tuple[float, float, float, float]:
    """Pixel bbox of points dilated by ``pad`` metres, through the camera's reported 4x4 matrices."""
    offs = np.array([[x, y, z] for x in (-pad, pad) for y in (-pad, pad) for z in (-pad, pad)])
    p = (pts[:, None, :] + offs).reshape(-1, 3)
    clip = (cam.projection @ cam.world_to_camera @ np.c_[p, np.ones(len(p))].T).T
    ndc = clip[:, :3] / clip[:, 3:4]
    u = (ndc[:, 0] + 1) / 2 * cam.width
    v = (1 - ndc[:, 1]) / 2 * cam.height
    return u.min(), v.min(), u.max(), v.max()


def _classify(img: np.ndarray, colors: np.ndarray) -> np.ndarray:
    """Index of the character colour each pixel shows (shaded = scaled), -1 for grey/ground/text."""
    rgb = img[..., :3]
    mx, mn = rgb.max(axis=-1), rgb.min(axis=-1)
    sat = (mx - mn) / np.maximum(mx, 1e-6)
    v = rgb / np.maximum(np.linalg.norm(rgb, axis=-1, keepdims=True), 1e-6)
    c = colors / np.linalg.norm(colors, axis=1, keepdims=True)
    cos = v @ c.T
    best = cos.argmax(axis=-1)
    ok = (sat > 0.35) & (mx > 0.08) & (cos.max(axis=-1) > 0.985)
    return np.where(ok, best, -1)


@pytest.fixture(scope="module")
def crowd(tmp_path_factory) -> Path:
    return write_crowd(tmp_path_factory.mktemp("stage") / "crowd.usda", PLACES, n_frames=6)


@pytest.mark.parametrize("camera", ["auto", "top", "orbit"])
def test_each_character_is_drawn_where_usdskel_puts_it(crowd: Path, tmp_path: Path, camera: str) -> None:
    res = render_preview(crowd, tmp_path, frames=(0, 4), size=SIZE, camera=camera, progress=False)
    assert [p.name for p in res.frames] == [f"frame_{i:04d}.png" for i in range(1, 6)]
    colors = character_colors(3)
    for k in (0, 4):
        img = _read(res.frames[k])
        assert img.shape == (SIZE[1], SIZE[0], 3)
        cls = _classify(img, colors)
        joints = _pxr_joints(crowd, float(k))
        assert len(joints) == 3
        for c in range(3):
            ys, xs = np.nonzero(cls == c)
            assert len(xs) > 80, f"character {c} covers only {len(xs)} px ({camera}, frame {k})"
            u0, v0, u1, v1 = _project_box(res.stats[k].camera, joints[c], 0.2)
            inside = (xs + 0.5 >= u0) & (xs + 0.5 <= u1) & (ys + 0.5 >= v0) & (ys + 0.5 <= v1)
            assert inside.mean() >= 0.9, f"character {c}: {inside.mean():.2f} inside ({camera}, frame {k})"
            # the renderer's own pixel count agrees with what the picture shows
            assert abs(res.stats[k].pixels[c] - len(xs)) <= 0.25 * res.stats[k].pixels[c]
    if camera == "orbit":
        assert not np.allclose(res.stats[0].camera.eye, res.stats[4].camera.eye)
    else:
        np.testing.assert_array_equal(res.stats[0].camera.world_to_camera, res.stats[4].camera.world_to_camera)
    assert not list(tmp_path.glob(".usdinteract-*")), "temporary folder left behind"


def test_frames_of_a_moving_scene_differ(crowd: Path, tmp_path: Path) -> None:
    res = render_preview(crowd, tmp_path, frames=(0, 5), size=SIZE, progress=False)
    imgs = [_read(p) for p in res.frames]
    for a, b in zip(imgs, imgs[1:], strict=False):
        changed = (np.abs(a - b).max(axis=-1) > 0.05).sum()
        assert changed > 20, f"only {changed} pixels changed between consecutive frames"
    # the walker (character 1) moves 3 cm a frame along -X: its pixels drift left on screen
    cls0, cls5 = _classify(imgs[0], character_colors(3)), _classify(imgs[5], character_colors(3))
    x0, x5 = np.nonzero(cls0 == 1)[1].mean(), np.nonzero(cls5 == 1)[1].mean()
    assert x0 - x5 > 1.0


def test_gif_has_one_subimage_per_frame_and_sheet_its_grid(crowd: Path, tmp_path: Path) -> None:
    res = render_preview(crowd, tmp_path, frames=(1, 5), size=SIZE, gif=True, sheet=True, progress=False)
    inp = oiio.ImageInput.open(str(res.gif))
    fps = inp.spec().getattribute("FramesPerSecond")
    n = 0
    while inp.seek_subimage(n, 0):
        n += 1
    inp.close()
    assert n == 5
    assert fps is not None and abs(fps[0] / fps[1] - 30.0) < 4.0
    sheet = _read(res.sheet)
    cols = int(np.ceil(np.sqrt(5 * 1.5)))
    w, h = sheet_layout(5, cols, (SIZE[0], SIZE[1])).size
    assert sheet.shape[:2] == (h, w)


def test_contact_sheet_places_tiles_on_the_grid() -> None:
    cols = np.array([[0.8, 0.1, 0.1], [0.1, 0.8, 0.1], [0.1, 0.1, 0.8], [0.8, 0.8, 0.1], [0.5, 0.5, 0.5]])
    imgs = [np.broadcast_to(c, (60, 120, 3)).astype(np.float32) for c in cols]
    sheet = contact_sheet(imgs, [f"tile {i}" for i in range(5)], columns=2, tile_width=60)
    lay = sheet_layout(5, 2, (60, 30))
    assert (lay.rows, lay.columns) == (3, 2)
    assert sheet.shape == (lay.size[1], lay.size[0], 3)
    for i, c in enumerate(cols):
        x, y = lay.origin(i)
        np.testing.assert_allclose(sheet[y + 15, x + 30], c, atol=1e-3)
        strip = sheet[y + 30:y + 30 + lay.label_height, x:x + 60]
        assert strip.max() > 0.5, f"no label text under tile {i}"
    # the empty sixth cell stays background
    x, y = lay.origin(5)
    assert sheet[y + 15, x + 30].max() < 0.1


def test_exr_output_is_linear_and_readable(crowd: Path, tmp_path: Path) -> None:
    res = render_preview(crowd, tmp_path, frames=(2, 3), size=SIZE, fmt="exr", progress=False)
    assert [p.suffix for p in res.frames] == [".exr", ".exr"]
    inp = oiio.ImageInput.open(str(res.frames[0]))
    spec = inp.spec()
    px = np.asarray(inp.read_image(oiio.FLOAT))
    inp.close()
    assert (spec.width, spec.height, spec.nchannels) == (*SIZE, 3)
    assert spec.format == oiio.TypeDesc("half")
    assert np.isfinite(px).all() and px.max() > 0.3
    cls = _classify(px, character_colors(3, linear=True))
    assert all((cls == c).sum() > 80 for c in range(3))


def test_reader_converts_z_up_centimetres_and_parent_xforms(tmp_path: Path) -> None:
    # cm, Z up, both characters under an Xform translated by (100, 50, 0) cm
    path = write_crowd(tmp_path / "zup.usda", [((-150.0, 0.0), 0.0, 0.0), ((150.0, 0.0), 0.0, 0.0)],
                       n_frames=2, up_axis="Z", meters_per_unit=0.01, parent_offset=(100.0, 50.0, 0.0))
    tracks = read_scene(path)
    hips = np.array([c.positions[0, 0] for c in tracks.characters])
    # stage (x, y, z) cm -> project (x, z, -y) m; hips are 0.95 m up
    np.testing.assert_allclose(hips, [[-0.5, 0.95, -0.5], [2.5, 0.95, -0.5]], atol=1e-4)
    res = render_preview(path, tmp_path / "out", size=SIZE, progress=False)
    assert (res.stats[0].pixels > 80).all()


def _library_stage(path: Path) -> Path:
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)  # unauthored means centimetres
    stage.DefinePrim("/Library", "Scope")
    for clip in ("walkA", "fightB"):
        add_character(stage, f"/Library/Motion/{clip}", (0.0, 0.0, 0.0), 0.0, 12, 0.02, anim_on_root=False,
                      anim_name="Skel/Anim")
    units = [("walk", "walkA", 0, 11, -1), ("jab", "fightB", 2, 9, 5), ("avoid", "fightB", 0, 4, -1)]
    for name, clip, s, e, k in units:
        prim = stage.DefinePrim(f"/Library/Actions/{name}", "UsdInteractActionUnit")
        prim.CreateAttribute("label", Sdf.ValueTypeNames.Token).Set(name)
        prim.CreateAttribute("clip", Sdf.ValueTypeNames.String).Set(clip)
        prim.CreateAttribute("startFrame", Sdf.ValueTypeNames.Int).Set(s)
        prim.CreateAttribute("endFrame", Sdf.ValueTypeNames.Int).Set(e)
        prim.CreateAttribute("keyFrame", Sdf.ValueTypeNames.Int).Set(k)
        prim.CreateRelationship("animation").SetTargets([Sdf.Path(f"/Library/Motion/{clip}/Skel/Anim")])
    stage.GetRootLayer().Save()
    return path


def test_library_sheet_shows_every_unit(tmp_path: Path) -> None:
    lib = _library_stage(tmp_path / "lib.usda")
    paths = library_sheets(lib, tmp_path / "sheets", tile=(120, 120), progress=False)
    assert [p.name for p in paths] == ["library_01.png"]
    img = _read(paths[0])
    lay = sheet_layout(3, 8, (120, 120))
    assert img.shape[:2] == (lay.size[1], lay.size[0])
    colour = character_colors(1)
    for i in range(3):
        x, y = lay.origin(i)
        tile = img[y:y + 120, x:x + 120]
        ys, _ = np.nonzero(_classify(tile, colour) == 0)
        assert len(ys) > 150, f"unit {i} tile shows no character"
        # framed on the pose: a standing figure spans most of the tile height
        assert np.ptp(ys) > 0.5 * 120, f"unit {i}: figure only {np.ptp(ys)} px tall"


def test_bad_inputs_fail_with_the_file_named(tmp_path: Path) -> None:
    with pytest.raises(UsdInteractError, match="nope.usda"):
        render_preview(tmp_path / "nope.usda", tmp_path / "o", progress=False)
    empty = tmp_path / "empty.usda"
    empty_stage = Usd.Stage.CreateNew(str(empty))
    empty_stage.GetRootLayer().Save()
    with pytest.raises(UsdInteractError, match="empty.usda.*no UsdSkel Skeleton"):
        render_preview(empty, tmp_path / "o", progress=False)
    with pytest.raises(UsdInteractError, match="camera"):
        render_preview(empty, tmp_path / "o", camera="side", progress=False)
