"""Preview graphics: the pictures show each character where USD says it is."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest
from helpers import assert_one_line_error, copy_stage, skel_world_positions
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from usdinteract.errors import UsdInteractError
from usdinteract.ground import TORSO_RADIUS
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


def _pxr_joint_map(stage_path: Path, frames) -> dict[str, np.ndarray]:
    """Skeleton path -> (F, J, 3) world joint positions (m) at ``frames``, straight from UsdSkel
    (``helpers.skel_world_positions``, independent of the preview's reader), in stage traversal order."""
    stage = Usd.Stage.Open(str(stage_path))
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    return {str(p.GetPath()): skel_world_positions(stage, p, frames) * mpu
            for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)}


def _pxr_joints(stage_path: Path, time: float) -> list[np.ndarray]:
    return [j[0] for j in _pxr_joint_map(stage_path, [time]).values()]


def _srgb_encode(c: np.ndarray) -> np.ndarray:
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def _classify_shaded(img: np.ndarray, colors_srgb: np.ndarray, tol: float = 5 / 255) -> np.ndarray:
    """Character index per pixel: the colour whose shaded versions sRGB(k * linear colour) pass closest.

    Stricter than ``_classify`` (which compares hue directions): with a dozen
    palette colours some hues are within a couple of degrees, but their
    shading curves stay apart. -1 where no curve passes within ``tol``.
    """
    lin = np.where(colors_srgb <= 0.04045, colors_srgb / 12.92, ((colors_srgb + 0.055) / 1.055) ** 2.4)
    k = np.linspace(0.1, 1.35, 160)
    curves = _srgb_encode(lin[:, None, :] * k[None, :, None])  # (C, K, 3)
    rgb = img[..., :3]
    cand = (rgb.max(axis=-1) - rgb.min(axis=-1)) > 0.06
    px = rgb[cand]
    d = np.full((len(px), len(colors_srgb)), np.inf)
    for c in range(len(colors_srgb)):
        d[:, c] = (np.abs(px[:, None, :] - curves[c][None]).max(axis=-1)).min(axis=1)
    best = d.argmin(axis=1)
    out = np.full(rgb.shape[:2], -1)
    out[cand] = np.where(d.min(axis=1) < tol, best, -1)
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
def crowd(build_once) -> Path:
    """A three-character, six-frame crowd (``write_crowd``), written once per run (read-only)."""
    return build_once("preview-crowd", lambda d: write_crowd(d / "crowd.usda", PLACES, n_frames=6)) / "crowd.usda"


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


def test_bad_range_and_output_folder_fail_with_the_file_named(crowd: Path, tmp_path: Path) -> None:
    for rng in ((3, 9), (-2, 1), (7, 8)):  # the crowd has frames 0..5
        with pytest.raises(UsdInteractError, match=rf"crowd.usda: frames {rng[0]}:{rng[1]} are outside.*0:5"):
            render_preview(crowd, tmp_path / "o", frames=rng, progress=False)
    a_file = tmp_path / "taken"
    a_file.write_text("x")
    with pytest.raises(UsdInteractError, match="taken: output folder is a file"):
        render_preview(crowd, a_file, frames=(0, 1), size=SIZE, progress=False)
    with pytest.raises(UsdInteractError, match="taken/sub: cannot write the output folder"):
        render_preview(crowd, a_file / "sub", frames=(0, 1), size=SIZE, progress=False)
    with pytest.raises(UsdInteractError, match="taken: output folder is a file"):
        library_sheets(_library_stage(tmp_path / "lib.usda"), a_file, progress=False)
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "readonly"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            with pytest.raises(UsdInteractError, match="readonly: cannot write the output folder"):
                render_preview(crowd, ro, frames=(0, 1), size=SIZE, progress=False)
        finally:
            ro.chmod(0o700)
    assert not list(tmp_path.glob("o")), "a failed preview created its output folder"


@pytest.mark.parametrize("case", ["no skeletons", "range", "output is a file", "no such stage"])
def test_cli_preview_errors_are_one_line_exit_1(crowd: Path, tmp_path: Path, case: str) -> None:
    from click.testing import CliRunner

    from usdinteract.cli import main

    empty = tmp_path / "empty.usda"
    empty_stage = Usd.Stage.CreateNew(str(empty))
    empty_stage.GetRootLayer().Save()
    (tmp_path / "taken").write_text("x")
    args, named = {
        "no skeletons": ([str(empty), "-o", str(tmp_path / "o")], "empty.usda"),
        "range": ([str(crowd), "-o", str(tmp_path / "o"), "--frames", "2:40"], "crowd.usda"),
        "output is a file": ([str(crowd), "-o", str(tmp_path / "taken"), "--frames", "0:1"], "taken"),
        "no such stage": ([str(tmp_path / "nope.usda"), "-o", str(tmp_path / "o")], "nope.usda"),
    }[case]
    res = CliRunner().invoke(main, ["preview", *args])
    assert assert_one_line_error(res, named).startswith("usdinteract: error: "), res.stderr


# --- the project's own stages: the built-in library with its patches, a composed scene ----------------------
# conftest's builtin_* and small_scene fixtures are built once per run and shared with other modules; the
# expected counts come from them (the full patch set, the composed Scene), not from constants.
def test_patch_key_frame_is_the_first_strikes_impact(builtin_lib, builtin_patches, builtin_patched) -> None:
    from usdinteract.preview.shot import patch_key_frame
    from usdinteract.usd.patches_io import patch_prims

    lib = builtin_lib
    stage = Usd.Stage.Open(str(builtin_patched))
    keys = {k.name: k for k in (patch_key_frame(stage, p, "LIB") for p in patch_prims(stage))}
    assert sorted(keys) == sorted(p.name for p in builtin_patches)
    for patch in builtin_patches:
        # from the Python patch and library, not the stage: each attack's key frame in patch time
        hits = [round(t * lib.fps) + lib.unit(u).key_frame - lib.unit(u).start
                for a in patch.actors for u, t in zip(a.units, a.start_times, strict=True)
                if lib.unit(u).kind == "attack" and lib.unit(u).key_frame is not None]
        assert hits, f"{patch.name} has no strike"
        assert keys[patch.name].frame == min(hits), patch.name
        assert keys[patch.name].reason.endswith("impact")


PATTERNS = ("jab_hit_head", "straight_hit_head", "jab_avoid", "jab_avoid_straight_hit", "low_kick_dodge",
            "dodge_counter")


@pytest.fixture(scope="module")
def sheet_library(build_once, builtin_library, builtin_lib, builtin_patches) -> tuple[Path, list]:
    """``builtin_library`` plus the best patch of each of ``PATTERNS`` (one sheet of six patch tiles, where
    ``builtin_patched`` would render every built-in patch), written once per run; its LIB.usda and those patches."""
    from usdinteract.usd.patches_io import write_patches

    best: dict[str, object] = {}
    for patch in builtin_patches:  # pattern order, best first
        if patch.pattern in PATTERNS:
            best.setdefault(patch.pattern, patch)
    patches = list(best.values())

    def build(d: Path) -> None:
        write_patches(copy_stage(builtin_library, d), builtin_lib, patches)

    return build_once("preview-sheet-library", build) / "LIB.usda", patches


def test_library_sheets_show_every_unit_and_every_patch_with_both_actors(builtin_lib, sheet_library,
                                                                          tmp_path: Path) -> None:
    lib, (library, patches) = builtin_lib, sheet_library
    assert len(patches) == len(PATTERNS)
    tile = (120, 120)
    paths = library_sheets(library, tmp_path, tile=tile, progress=False)
    assert [p.name for p in paths] == ["library_01.png", "patches_01.png"]
    n = len(patches)
    img = _read(paths[1])
    lay = sheet_layout(n, 8, tile)
    assert img.shape[:2] == (lay.size[1], lay.size[0]), "one tile per patch"
    colors = character_colors(2)
    for i in range(lay.rows * lay.columns):
        x, y = lay.origin(i)
        cls = _classify(img[y:y + tile[1], x:x + tile[0]], colors)
        if i >= n:
            assert (cls >= 0).sum() == 0, f"cell {i} past the last patch is not empty"
            continue
        a, b = (cls == 0).sum(), (cls == 1).sum()
        assert a > 150 and b > 150, f"patch {patches[i].name}: actor pixels {a}, {b}"
        ys, xs = np.nonzero(cls >= 0)
        assert np.ptp(ys) > 0.45 * tile[1], f"patch {i} not framed: pair only {np.ptp(ys)} px tall"
        # the label strip under the tile carries text
        assert img[y + tile[1]:y + tile[1] + lay.label_height, x:x + tile[0]].max() > 0.5
    units = _read(paths[0])
    assert units.shape[:2] == sheet_layout(len(lib.units), 8, tile).size[::-1]
    # without a patches layer, only the units sheet
    only = library_sheets(_library_stage(tmp_path / "plain.usda"), tmp_path / "plain", tile=tile, progress=False)
    assert [p.name for p in only] == ["library_01.png"]


def test_composed_scene_preview_puts_each_character_where_usdskel_does(small_scene, small_scene_object,
                                                                        tmp_path: Path) -> None:
    size = (480, 270)
    n_chars = len(small_scene_object.characters)
    last = int(small_scene_object.frames) - 1
    res = render_preview(small_scene, tmp_path, frames=(0, last), size=size, gif=True, sheet=True, progress=False)
    assert len(res.characters) == n_chars == 12
    assert not any(c.startswith("/Scene/Library") for c in res.characters), "the library class was drawn"
    assert len(res.frames) == last + 1
    from usdinteract.preview.write import count_subimages

    assert count_subimages(res.gif) == res.gif_frames == last + 1, "--frames keeps every frame in the GIF"
    colors = character_colors(n_chars)
    checked_frames = (0, last // 2, last)
    joints_at = _pxr_joint_map(small_scene, checked_frames)  # one UsdSkel read for the three frames
    for i, k in enumerate(checked_frames):
        img = _read(res.frames[k])
        cls = _classify_shaded(img, colors)
        joints = {path: j[i] for path, j in joints_at.items()}
        checked = 0
        for c, path in enumerate(res.characters):
            ys, xs = np.nonzero(cls == c)
            if res.stats[k].pixels[c] < 60:  # hidden behind others or off-frame
                continue
            checked += 1
            assert abs(len(xs) - res.stats[k].pixels[c]) <= 0.3 * res.stats[k].pixels[c], (path, k)
            u0, v0, u1, v1 = _project_box(res.stats[k].camera, joints[path], 0.25)
            inside = (xs + 0.5 >= u0) & (xs + 0.5 <= u1) & (ys + 0.5 >= v0) & (ys + 0.5 <= v1)
            assert inside.mean() >= 0.97, f"{path}: {inside.mean():.2f} inside at frame {k}"
        assert checked >= 8, f"only {checked} characters visible enough at frame {k}"
        # each instance plays at its own place (not all at the shared prototype's)
        hips = np.array([joints[p][0] for p in res.characters])
        gaps = np.linalg.norm(hips[:, None, [0, 2]] - hips[None, :, [0, 2]], axis=-1)
        # (a shared prototype's place would put every pair at 0; torsos never come closer than two radii)
        assert gaps[np.triu_indices(n_chars, 1)].min() > 2 * TORSO_RADIUS


def test_long_shot_gif_is_subsampled_unless_frames_are_given(tmp_path: Path) -> None:
    from usdinteract.preview.write import GIF_MAX_FRAMES, count_subimages, gif_plan

    idx, gsize, step = gif_plan(600, (1280, 720))
    assert (len(idx), gsize, step) == (150, (426, 240), 4)
    idx, gsize, step = gif_plan(600, (1280, 720), exact=True)
    assert (len(idx), gsize, step) == (600, (426, 240), 1)
    assert gif_plan(100, (1280, 720))[1:] == ((640, 360), 1)

    n = 400
    stage = write_crowd(tmp_path / "long.usda", PLACES, n_frames=n)
    small = (64, 36)
    a = render_preview(stage, tmp_path / "a", size=small, gif=True, progress=False, workers=2)
    assert a.workers == 2 and len(a.frames) == n
    assert count_subimages(a.gif) == a.gif_frames == -(-n // 3) <= GIF_MAX_FRAMES
    inp = oiio.ImageInput.open(str(a.gif))
    fps = inp.spec().getattribute("FramesPerSecond")
    inp.close()
    assert abs(fps[0] / fps[1] - 10.0) < 1.0, "a subsampled GIF still plays at the shot's speed"
    b = render_preview(stage, tmp_path / "b", frames=(0, n - 1), size=small, gif=True, progress=False, workers=1)
    assert count_subimages(b.gif) == n
    for i in (0, n // 2, n - 1):  # worker processes render the very same frames
        assert a.frames[i].read_bytes() == b.frames[i].read_bytes()
    np.testing.assert_array_equal(np.array([s.pixels for s in a.stats]), np.array([s.pixels for s in b.stats]))
