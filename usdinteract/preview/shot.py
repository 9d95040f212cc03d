"""Preview of a UsdSkel stage: image sequence, animated GIF, contact sheet; library sheets."""

from __future__ import annotations

import contextlib
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pxr import Usd, UsdSkel

from ..atomic import atomic_dir_outputs
from ..errors import UsdInteractError
from ..palette import character_colors
from ..usd import names as N
from ..usd import schema as S
from ..usd.library_io import read_authored_unit, unit_prims
from ..usd.patches_io import patch_prims, read_patch_outline
from .camera import CAMERA_MODES, Camera, shot_cameras
from .frames import FrameJob, default_workers, render_frames
from .render import Capsules, Shadows, render_frame
from .scene import SceneTracks, open_stage, read_scene
from .sheets import contact_sheet
from .write import FORMATS, GifWriter, gif_plan, resize, write_image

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
    gif_frames: int = 0
    workers: int = 1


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


def _prepare_output(out: Path) -> None:
    """Create the output folder or raise a one-line error naming it (a file there, no permission ...)."""
    try:
        if out.exists() and not out.is_dir():
            raise UsdInteractError("output folder is a file", where=out)
        out.mkdir(parents=True, exist_ok=True)
        if not os.access(out, os.W_OK | os.X_OK):
            raise PermissionError(13, "Permission denied", str(out))
    except UsdInteractError:
        raise
    except OSError as err:
        raise UsdInteractError(f"cannot write the output folder: {err.strerror or err}", where=out) from None


@contextlib.contextmanager
def _writing(out: Path, targets: list[Path]):
    """``atomic_dir_outputs`` with OS errors (full disk, permissions) as one-line errors naming ``out``."""
    try:
        with atomic_dir_outputs(targets) as tmp:
            yield tmp
    except OSError as err:
        name = err.filename or out
        raise UsdInteractError(f"cannot write preview: {err.strerror or err}", where=name) from None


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
    workers: int | None = None,
    progress: bool = True,
) -> PreviewResult:
    """Render every Skeleton of a UsdSkel stage to ``out_dir/frame_0001.<fmt>`` ...

    Optional ``preview.gif`` (animated, at the stage's rate; see
    ``write.gif_plan`` for how a long shot is subsampled and scaled unless
    ``frames`` is given) and ``sheet.png`` (a contact sheet of up to 24 evenly
    spaced frames). ``frames`` is an inclusive time-code range inside the
    stage's. ``workers`` processes render the frames (default: 1 for short
    shots, the available CPUs for 48 frames or more; they are spawned, so a
    script calling this at top level needs ``if __name__ == "__main__":`` to
    use them, see ``frames.spawn_safe``). All files appear at once (temp
    names, then rename) when rendering succeeds; errors (no skeletons, a
    range outside the stage, an unwritable folder) are one-line
    ``UsdInteractError``s naming the file.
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
    _prepare_output(out)
    n = len(tracks.frames)
    geo = ShotGeometry(tracks)
    cams = shot_cameras(geo.positions.reshape(-1, 3), n, (width, height), camera, tracks.fps)
    colors = character_colors(len(tracks.characters), linear=True)
    paths = [out / f"frame_{i + 1:04d}.{fmt}" for i in range(n)]
    gif_path = out / "preview.gif" if gif else None
    sheet_path = out / "sheet.png" if sheet else None
    targets = paths + [p for p in (gif_path, sheet_path) if p is not None]
    gif_idx, gif_size, gif_step = gif_plan(n, (width, height), exact=frames is not None)
    sheet_idx = np.unique(np.linspace(0, n - 1, min(n, SHEET_TILES)).round().astype(int))
    tw = min(320, width)
    first, last = int(tracks.frames[0]), int(tracks.frames[-1])
    n_workers = default_workers(n) if workers is None else max(1, int(workers))
    stats: list[FrameStats] = []
    thumbs: list[tuple[np.ndarray, str]] = []
    with _writing(out, targets) as tmp:
        job = FrameJob(
            geometry=geo, cameras=cams, colors=colors,
            labels=[_frame_label(int(fr), first, last, tracks.fps) for fr in tracks.frames],
            label_size=max(10, height // 36), fmt=fmt, paths=paths, write_to=[tmp[p] for p in paths],
            gif_frames=frozenset(gif_idx.tolist()) if gif else frozenset(), gif_size=gif_size if gif else None,
            sheet_frames=frozenset(sheet_idx.tolist()) if sheet else frozenset(),
            thumb_size=(tw, max(1, round(tw * height / width))) if sheet else None,
        )
        gw = GifWriter(gif_path, gif_size, tracks.fps, tmp[gif_path], step=gif_step) if gif_path else None
        with _progress(n, progress, "preview") as bar:
            for fo in render_frames(job, n_workers):
                fr = int(tracks.frames[fo.index])
                if gw is not None and fo.gif is not None:
                    gw.append(fo.gif)
                if fo.thumb is not None:
                    thumbs.append((fo.thumb, f"frame {fr}"))
                stats.append(FrameStats(fr, paths[fo.index], cams[fo.index], fo.pixels, fo.capsules, fo.seconds))
                bar.update(1)
        if gw is not None:
            gw.close()
        if sheet_path is not None:
            cols = int(np.ceil(np.sqrt(len(thumbs) * 1.5)))
            write_image(sheet_path, contact_sheet([t for t, _ in thumbs], [s for _, s in thumbs], cols,
                                                  tile_width=thumbs[0][0].shape[1]), "png", tmp[sheet_path])
    return PreviewResult(frames=paths, gif=gif_path, sheet=sheet_path, stats=stats, colors=colors,
                         characters=[c.path for c in tracks.characters], gif_frames=gw.frames if gw else 0,
                         workers=n_workers)


# --- library sheets -------------------------------------------------------
@dataclass
class _Unit:
    path: str
    label: str
    clip: str
    frame: int
    root: str


def _skel_root(stage: Usd.Stage, path: str | None) -> str | None:
    """The SkelRoot at or above ``path``, None when there is none."""
    p = stage.GetPrimAtPath(path) if path else None
    while p and not p.IsPseudoRoot() and not p.IsA(UsdSkel.Root):
        p = p.GetParent()
    return str(p.GetPath()) if p and p.IsA(UsdSkel.Root) else None


def _library_units(stage: Usd.Stage, where: str) -> list[_Unit]:
    """Every ActionUnit with the frame to draw (key frame, else middle) and the SkelRoot of its animation
    (else the library's clip of its name)."""
    units = []
    for prim in unit_prims(stage):
        u = read_authored_unit(prim)
        if u.label is None or u.start is None or u.end is None:
            raise UsdInteractError("ActionUnit needs label, startFrame and endFrame", where=where, prim=u.path)
        frame = u.key_frame if u.key_frame is not None else (u.start + u.end) // 2
        root = _skel_root(stage, u.animation)
        if root is None and u.clip:
            cand = stage.GetPrimAtPath(f"{N.MOTION}/{u.clip}")
            root = str(cand.GetPath()) if cand else None
        if root is None:
            raise UsdInteractError("ActionUnit's animation is not under a SkelRoot", where=where, prim=u.path)
        units.append(_Unit(u.path, u.label, u.clip or "", frame, root))
    return units


@dataclass
class PatchKey:
    """A patch's key frame: ``frame`` (patch time code) and what happens then."""

    path: str
    name: str
    frame: int
    reason: str


def patch_key_frame(stage: Usd.Stage, prim: Usd.Prim, where: str) -> PatchKey:
    """The frame that shows what a patch is about: the impact of its first strike.

    From the patch's own data: each PatchActor's played units (``units`` in
    ``usdinteract:unitOrder``) start at ``unitStartTimes``; a unit with a key
    frame reaches it ``keyFrame - startFrame`` frames after its start. The
    key frame is the earliest such frame of an ``attack`` unit (the first
    strike's impact, the instant the search scores the contact and times the
    reaction to); without one, the earliest key frame of any unit (a
    reaction's receive frame); without any, the middle of the patch.
    """
    patch = read_patch_outline(stage, prim)
    fps = patch.fps
    last = int(round(patch.duration * fps))
    found: list[tuple[int, int, str]] = []  # (priority, frame, reason)
    for actor, played in patch.actors:
        if played is None:
            raise UsdInteractError("PatchActor's units, unitOrder and unitStartTimes do not match", where=where,
                                   prim=actor)
        for target, t in played:
            unit = stage.GetPrimAtPath(target)
            if not unit or unit.GetTypeName() != S.ACTION_UNIT:
                raise UsdInteractError(f"units targets {target}, not an ActionUnit", where=where, prim=actor)
            u = read_authored_unit(unit)
            if u.key_frame is None:
                continue
            frame = int(round(t * fps)) + u.key_frame - (0 if u.start is None else u.start)
            attack = u.kind == N.ATTACK
            label = u.label if u.label is not None else unit.GetName()
            found.append((0 if attack else 1, frame, f"{label} {'impact' if attack else 'key frame'}"))
    if found:
        _, frame, reason = min(found)
    else:
        frame, reason = last // 2, "middle"
    return PatchKey(patch.path, patch.name, int(np.clip(frame, 0, max(last, 0))), reason)


def _tile(stage: Usd.Stage, frame: int, under: str, n_chars: int, tile: tuple[int, int], where: str) -> np.ndarray:
    """One sheet tile: the first ``n_chars`` skeletons below ``under`` at ``frame``, framed on them.

    Rendered at twice the size and filtered down (antialiasing).
    """
    tracks = read_scene(stage, np.array([frame]), under=under)
    tracks.characters.sort(key=lambda c: c.path)
    if len(tracks.characters) < n_chars:
        raise UsdInteractError(f"{len(tracks.characters)} Skeletons below the prim, expected {n_chars}",
                               where=where, prim=under)
    tracks.characters = tracks.characters[:n_chars]
    geo = ShotGeometry(tracks)
    tw, th = tile
    cam = shot_cameras(geo.positions.reshape(-1, 3), 1, (2 * tw, 2 * th), "auto", tracks.fps)[0]
    buf = render_frame(cam, geo.capsules(0), character_colors(n_chars, linear=True), geo.shadows(0))
    return resize(buf.rgb, tw, th)


def _sheet_files(out: Path, prefix: str, images: list[np.ndarray], labels: list[str], columns: int, rows: int,
                 tile_width: int) -> list[tuple[Path, np.ndarray]]:
    per = columns * rows
    return [(out / f"{prefix}_{k + 1:02d}.png",
             contact_sheet(images[k * per:(k + 1) * per], labels[k * per:(k + 1) * per], columns,
                           tile_width=tile_width))
            for k in range(-(-len(images) // per))]


def library_sheets(lib_path: str | Path, out_dir: str | Path, *, columns: int = 8, rows: int = 6,
                   tile: tuple[int, int] = (240, 240), patches: bool = True, progress: bool = True) -> list[Path]:
    """Contact sheets of a library: every action unit, and every interaction patch, at its key frame.

    ``library_01.png`` ...: each unit at its key frame (or middle frame),
    labelled ``label @frame``, one character. ``patches_01.png`` ... (when
    ``patches`` and the stage has a patches layer): each patch at its key
    frame (``patch_key_frame``: its first strike's impact), every actor in
    its own colour (actor k the k-th palette colour), framed on them,
    labelled ``name @frame``. ``columns`` x
    ``rows`` tiles per sheet. All files appear at once.
    """
    where = str(lib_path)
    stage = open_stage(lib_path)
    units = _library_units(stage, where)
    if not units:
        raise UsdInteractError("no UsdInteractActionUnit prims on the stage", where=where)
    prims = patch_prims(stage) if patches else []
    keys = [patch_key_frame(stage, p, where) for p in prims]
    # every actor of a patch (two to four), each in its own colour
    actors = [sum(1 for c in p.GetChildren() if c.GetTypeName() == S.PATCH_ACTOR) for p in prims]
    out = Path(out_dir)
    _prepare_output(out)
    images, labels, p_images, p_labels = [], [], [], []
    with _progress(len(units) + len(keys), progress, "library sheets") as bar:
        for u in units:
            images.append(_tile(stage, u.frame, u.root, 1, tile, where))
            labels.append(f"{u.label} @{u.frame}")
            bar.update(1)
        for k, n_actors in zip(keys, actors, strict=True):
            p_images.append(_tile(stage, k.frame, k.path, max(2, n_actors), tile, where))
            p_labels.append(f"{k.name} @{k.frame}")
            bar.update(1)
    sheets = _sheet_files(out, "library", images, labels, columns, rows, tile[0])
    if p_images:
        sheets += _sheet_files(out, "patches", p_images, p_labels, columns, rows, tile[0])
    with _writing(out, [p for p, _ in sheets]) as tmp:
        for p, img in sheets:
            write_image(p, img, "png", tmp[p])
    return [p for p, _ in sheets]
