"""Preview of a UsdSkel stage: image sequence, animated GIF, contact sheet; library sheets."""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pxr import Usd, UsdSkel

from ..atomic import atomic_dir_outputs
from ..errors import UsdInteractError
from ..usd import schema as S
from .camera import CAMERA_MODES, Camera, shot_cameras
from .render import Capsules, FrameBuffers, GroundCache, Shadows, character_colors, render_frame
from .scene import SceneTracks, open_stage, read_scene
from .sheets import contact_sheet
from .write import FORMATS, GifWriter, draw_label, resize, write_image

SHEET_TILES = 24  # frames on a shot's contact sheet, evenly spaced
_FOOT = re.compile(r"foot|ankle|toe|ball", re.IGNORECASE)


@dataclass
class FrameStats:
    """One rendered frame: its time code, file, camera, per-character pixel counts, render seconds."""

    frame: int
    path: Path | None
    camera: Camera
    pixels: np.ndarray
    capsules: int
    seconds: float


@dataclass
class PreviewResult:
    """What ``render_preview`` wrote."""

    frames: list[Path]
    gif: Path | None
    sheet: Path | None
    stats: list[FrameStats] = field(default_factory=list)
    colors: np.ndarray | None = None
    characters: list[str] = field(default_factory=list)


class ShotGeometry:
    """Capsules and contact shadows of every character, built per frame from concatenated arrays."""

    def __init__(self, tracks: SceneTracks) -> None:
        self.tracks = tracks
        ca, cb, rad, own, heads, hpar, hrad, roots, feet, feet_own = ([] for _ in range(10))
        off = 0
        for ci, ch in enumerate(tracks.characters):
            pos0 = ch.positions[0]
            keep = np.linalg.norm(pos0[ch.bones[:, 1]] - pos0[ch.bones[:, 0]], axis=1) > 1e-4 if len(ch.bones) else []
            bones = ch.bones[keep] if len(ch.bones) else ch.bones
            ca.append(bones[:, 0] + off)
            cb.append(bones[:, 1] + off)
            rad.append(ch.radii[keep] if len(ch.bones) else ch.radii)
            own.append(np.full(len(bones), ci))
            if ch.head >= 0:
                heads.append(ch.head + off)
                hpar.append((ch.parents[ch.head] if ch.parents[ch.head] >= 0 else ch.head) + off)
                hrad.append(ch.head_radius)
            roots.append(np.arange(len(ch.joint_names)) + off)
            f = [j for j, n in enumerate(ch.joint_names) if _FOOT.search(n.split("/")[-1])]
            if not f:  # no named feet: the two lowest joints at the first frame
                f = list(np.argsort(pos0[:, 1])[:2])
            feet.append(np.asarray(f, dtype=np.int64) + off)
            feet_own.append(np.full(len(f), ci))
            off += len(ch.joint_names)

        def cat(x: list, dt: type) -> np.ndarray:
            return np.concatenate(x).astype(dt) if x else np.zeros(0, dt)

        self.a, self.b = cat(ca, np.int64), cat(cb, np.int64)
        self.radius, self.owner = cat(rad, np.float64), cat(own, np.int64)
        self.heads, self.head_parent = np.array(heads, np.int64), np.array(hpar, np.int64)
        self.head_radius = np.array(hrad, np.float64)
        self.head_owner = np.array([ci for ci, ch in enumerate(tracks.characters) if ch.head >= 0], np.int64)
        self.char_joints = roots
        self.feet, self.feet_owner = cat(feet, np.int64), cat(feet_own, np.int64)
        self.positions = tracks.all_positions()

    def capsules(self, i: int) -> Capsules:
        p = self.positions[i]
        a, b = p[self.a], p[self.b]
        if len(self.heads):
            d = p[self.heads] - p[self.head_parent]
            n = np.linalg.norm(d, axis=1, keepdims=True)
            d = np.where(n > 1e-6, d / np.maximum(n, 1e-9), np.array([0.0, 1.0, 0.0]))
            c = p[self.heads] + d * (0.55 * self.head_radius[:, None])
            # a short capsule, not a sphere: the ray-capsule solve needs a non-zero axis
            ha = c - d * (0.25 * self.head_radius[:, None])
            hb = c + d * (0.25 * self.head_radius[:, None])
            a, b = np.concatenate([a, ha]), np.concatenate([b, hb])
            return Capsules(a, b, np.concatenate([self.radius, self.head_radius]),
                            np.concatenate([self.owner, self.head_owner]))
        return Capsules(a, b, self.radius, self.owner)

    def shadows(self, i: int) -> Shadows:
        p = self.positions[i]
        body = np.array([p[j][:, [0, 2]].mean(axis=0) for j in self.char_joints]).reshape(-1, 2)
        low = np.array([max(p[j][:, 1].min(), 0.0) for j in self.char_joints])
        fp = p[self.feet]
        fh = np.maximum(fp[:, 1], 0.0)
        xz = np.concatenate([body, fp[:, [0, 2]]])
        radius = np.concatenate([np.full(len(body), 0.45), 0.12 + 0.5 * fh])
        strength = np.concatenate([0.35 * np.exp(-low / 0.5), 0.5 * np.exp(-fh / 0.15)])
        return Shadows(xz, radius, strength)


def _frame_label(frame: int, first: int, last: int, fps: float) -> str:
    return f"frame {frame:4d}  [{first}-{last}]  {frame / fps:6.2f} s"


def _progress(total: int, enabled: bool, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, disable=not enabled or total < 2, desc=desc, unit="frame", leave=False)


def render_preview(
    stage_path: str | Path,
    out_dir: str | Path,
    *,
    frames: tuple[int, int] | None = None,
    size: tuple[int, int] = (1280, 720),
    gif: bool = False,
    sheet: bool = False,
    camera: str = "auto",
    fmt: str = "png",
    progress: bool = True,
) -> PreviewResult:
    """Render every Skeleton of a UsdSkel stage to ``out_dir/frame_0001.<fmt>`` ...

    Optional ``preview.gif`` (animated, at the stage's rate) and ``sheet.png``
    (a contact sheet of up to 24 evenly spaced frames). ``frames`` is an
    inclusive time-code range. All files appear at once (temp names, then
    rename) when rendering succeeds.
    """
    if camera not in CAMERA_MODES:
        raise UsdInteractError(f"unknown camera {camera!r}; one of {', '.join(CAMERA_MODES)}", where=stage_path)
    if fmt not in FORMATS:
        raise UsdInteractError(f"unknown format {fmt!r}; one of {', '.join(FORMATS)}", where=stage_path)
    width, height = int(size[0]), int(size[1])
    if width < 16 or height < 16:
        raise UsdInteractError(f"image size {width}x{height} too small", where=stage_path)
    tracks = read_scene(stage_path, frames)
    if not tracks.characters:
        raise UsdInteractError("no UsdSkel Skeleton with joints found on the stage", where=stage_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n = len(tracks.frames)
    geo = ShotGeometry(tracks)
    cams = shot_cameras(geo.positions.reshape(-1, 3), n, (width, height), camera, tracks.fps)
    colors = character_colors(len(tracks.characters), linear=True)
    paths = [out / f"frame_{i + 1:04d}.{fmt}" for i in range(n)]
    gif_path = out / "preview.gif" if gif else None
    sheet_path = out / "sheet.png" if sheet else None
    targets = paths + [p for p in (gif_path, sheet_path) if p is not None]
    sheet_idx = set(np.unique(np.linspace(0, n - 1, min(n, SHEET_TILES)).round().astype(int)).tolist())
    thumbs: list[tuple[np.ndarray, str]] = []
    stats: list[FrameStats] = []
    ground = GroundCache()
    first, last = int(tracks.frames[0]), int(tracks.frames[-1])
    label_size = max(10, height // 36)
    with atomic_dir_outputs(targets) as tmp:
        gw = GifWriter(gif_path, (width, height), tracks.fps, tmp[gif_path]) if gif_path else None
        with _progress(n, progress, "preview") as bar:
            for i, fr in enumerate(tracks.frames):
                t0 = time.perf_counter()
                buf: FrameBuffers = render_frame(cams[i], geo.capsules(i), colors, geo.shadows(i), ground)
                secs = time.perf_counter() - t0
                img = buf.rgb
                draw_label(img, _frame_label(int(fr), first, last, tracks.fps), label_size // 2, label_size // 2,
                           label_size)
                write_image(paths[i], img, fmt, tmp[paths[i]])
                if gw is not None:
                    gw.append(img)
                if i in sheet_idx and sheet_path is not None:
                    tw = min(320, width)
                    thumbs.append((resize(img, tw, max(1, round(tw * height / width))), f"frame {int(fr)}"))
                pix = np.bincount(buf.owner[buf.owner >= 0], minlength=len(colors))
                stats.append(FrameStats(int(fr), paths[i], cams[i], pix, len(geo.radius), secs))
                bar.update(1)
        if gw is not None:
            gw.close()
        if sheet_path is not None:
            cols = int(np.ceil(np.sqrt(len(thumbs) * 1.5)))
            write_image(sheet_path, contact_sheet([t for t, _ in thumbs], [s for _, s in thumbs], cols,
                                                  tile_width=thumbs[0][0].shape[1]), "png", tmp[sheet_path])
    return PreviewResult(frames=paths, gif=gif_path, sheet=sheet_path, stats=stats, colors=colors,
                         characters=[c.path for c in tracks.characters])


# --- library sheets -------------------------------------------------------
@dataclass
class _Unit:
    path: str
    label: str
    clip: str
    frame: int
    root: str


def _library_units(stage: Usd.Stage, where: str) -> list[_Unit]:
    units = []
    for prim in stage.Traverse():
        if prim.GetTypeName() != S.ACTION_UNIT:
            continue
        path = str(prim.GetPath())

        def get(name: str, default=None, prim=prim):
            a = prim.GetAttribute(name)
            return a.Get() if a and a.HasAuthoredValue() else default

        label, clip = get("label"), get("clip")
        start, end, key = get("startFrame"), get("endFrame"), get("keyFrame", -1)
        if label is None or start is None or end is None:
            raise UsdInteractError("ActionUnit needs label, startFrame and endFrame", where=where, prim=path)
        frame = int(key) if key is not None and int(key) >= 0 else (int(start) + int(end)) // 2
        rel = prim.GetRelationship("animation")
        targets = rel.GetTargets() if rel else []
        root = None
        if targets:
            p = stage.GetPrimAtPath(targets[0])
            while p and not p.IsPseudoRoot() and not p.IsA(UsdSkel.Root):
                p = p.GetParent()
            root = str(p.GetPath()) if p and p.IsA(UsdSkel.Root) else None
        if root is None and clip:
            cand = stage.GetPrimAtPath(f"/Library/Motion/{clip}")
            root = str(cand.GetPath()) if cand else None
        if root is None:
            raise UsdInteractError("ActionUnit's animation is not under a SkelRoot", where=where, prim=path)
        units.append(_Unit(path, str(label), str(clip or ""), frame, root))
    return units


def library_sheets(lib_path: str | Path, out_dir: str | Path, *, columns: int = 8, rows: int = 6,
                   tile: tuple[int, int] = (240, 240), progress: bool = True) -> list[Path]:
    """Contact sheets of every action unit at its key frame (or middle frame), labelled with its label.

    ``columns`` x ``rows`` units per sheet: ``library_01.png``, ``library_02.png`` ...
    Each tile is rendered at twice the size and filtered down (antialiasing).
    """
    where = str(lib_path)
    stage = open_stage(lib_path)
    units = _library_units(stage, where)
    if not units:
        raise UsdInteractError("no UsdInteractActionUnit prims on the stage", where=where)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tw, th = tile
    colors = character_colors(1, linear=True)
    images, labels = [], []
    with _progress(len(units), progress, "library sheet") as bar:
        for u in units:
            tracks = read_scene(stage, np.array([u.frame]), under=u.root)
            if not tracks.characters:
                raise UsdInteractError("no Skeleton under the unit's SkelRoot", where=where, prim=u.root)
            tracks.characters = tracks.characters[:1]
            geo = ShotGeometry(tracks)
            cam = shot_cameras(geo.positions.reshape(-1, 3), 1, (2 * tw, 2 * th), "auto", tracks.fps)[0]
            buf = render_frame(cam, geo.capsules(0), colors, geo.shadows(0))
            images.append(resize(buf.rgb, tw, th))
            labels.append(f"{u.label} @{u.frame}")
            bar.update(1)
    per = columns * rows
    paths = [out / f"library_{k + 1:02d}.png" for k in range(-(-len(units) // per))]
    with atomic_dir_outputs(paths) as tmp:
        for k, p in enumerate(paths):
            sl = slice(k * per, (k + 1) * per)
            write_image(p, contact_sheet(images[sl], labels[sl], columns, tile_width=tw), "png", tmp[p])
    return paths
