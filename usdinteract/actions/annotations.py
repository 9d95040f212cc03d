"""Annotation files: frame ranges and labels per clip, the reliable segmentation path.

Format (TOML)::

    [library]                 # optional
    fps = 30.0                # library frame rate (sources are resampled)
    units = "auto"            # BVH length units: "auto", "cm", "m", "mm", "inch", ...
    pose_threshold = 0.12     # standard-pose clustering threshold, metres RMS

    [[clip]]
    file = "../mocap/punch.bvh"   # relative to this file
    name = "punch"                # optional; default: the file stem as an identifier
    units = "cm"                  # optional; overrides [library] units

    [[clip.unit]]
    label = "jab"
    frames = [12, 48]             # inclusive, in the source file's frames
    effector = "l_hand"           # optional: joint name or role (l_hand, r_foot, head, ...)
    key_frame = 30                # optional: source frame of impact, inside frames
    name = "jab_01"               # optional unit name

Frames are the source file's frame numbers (0-based); when the library rate
differs they are mapped to library frames on load. Every error names the file
and the line of the offending entry.
"""

from __future__ import annotations

import os
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import tomli_w
from tqdm import tqdm

from ..errors import AnnotationError, UsdInteractError
from ..motion.clip import MotionClip
from ..motion.roles import RoleMap
from .unit import ActionUnit

_LIBRARY_KEYS = {"fps", "units", "pose_threshold"}
_CLIP_KEYS = {"file", "name", "units", "unit"}
_UNIT_KEYS = {"label", "frames", "effector", "key_frame", "name"}


@dataclass
class UnitSpec:
    """One ``[[clip.unit]]`` entry; frames are source frames, inclusive."""

    label: str
    frames: tuple[int, int]
    effector: str | None = None
    key_frame: int | None = None
    name: str | None = None
    line: int | None = field(default=None, compare=False)


@dataclass
class ClipSpec:
    """One ``[[clip]]`` table; ``file`` is resolved (absolute)."""

    file: Path
    name: str | None = None
    unit_specs: list[UnitSpec] = field(default_factory=list)
    length_units: str | None = None
    line: int | None = field(default=None, compare=False)

    @property
    def clip_name(self) -> str:
        return self.name or identifier(self.file.stem)


@dataclass
class Annotations:
    """A parsed annotation file."""

    clips: list[ClipSpec] = field(default_factory=list)
    fps: float | None = None
    length_units: str | None = None
    pose_threshold: float | None = None
    path: Path | None = field(default=None, compare=False)


def identifier(name: str) -> str:
    """A USD-safe identifier from a file stem ('dataset-1_walk' -> 'dataset_1_walk')."""
    s = re.sub(r"\W", "_", name)
    return s if s and not s[0].isdigit() else f"_{s}"


class _Lines:
    """Line numbers of tables and keys, found by scanning the text (tomllib gives none)."""

    _clip = re.compile(r"^\s*\[\[\s*clip\s*\]\]")
    _unit = re.compile(r"^\s*\[\[\s*clip\s*\.\s*unit\s*\]\]")
    _lib = re.compile(r"^\s*\[\s*library\s*\]")
    _key = re.compile(r"^\s*([A-Za-z0-9_\-]+)\s*=")

    def __init__(self, text: str) -> None:
        self.clip: list[int] = []
        self.unit: list[list[int]] = []
        self.keys: dict[tuple, int] = {}
        block: tuple = ("top",)
        for n, line in enumerate(text.splitlines(), start=1):
            if self._unit.match(line) and self.clip:
                self.unit[-1].append(n)
                block = ("unit", len(self.clip) - 1, len(self.unit[-1]) - 1)
            elif self._clip.match(line):
                self.clip.append(n)
                self.unit.append([])
                block = ("clip", len(self.clip) - 1)
            elif self._lib.match(line):
                block = ("library",)
                self.keys[block] = n
            elif m := self._key.match(line):
                self.keys.setdefault(block + (m.group(1),), n)

    def of_clip(self, i: int, key: str | None = None) -> int | None:
        if key and ("clip", i, key) in self.keys:
            return self.keys[("clip", i, key)]
        return self.clip[i] if i < len(self.clip) else None

    def of_unit(self, i: int, k: int, key: str | None = None) -> int | None:
        if key and ("unit", i, k, key) in self.keys:
            return self.keys[("unit", i, k, key)]
        if i < len(self.unit) and k < len(self.unit[i]):
            return self.unit[i][k]
        return self.of_clip(i)


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def read_annotations(path: str | Path, bvh_files: Sequence[str | Path] | None = None) -> Annotations:
    """Parse and validate an annotation file (file existence, frame order, key frames).

    ``bvh_files`` are BVH files given beside the annotation file (``--bvh``):
    a clip whose path does not resolve (the annotations moved away from the
    mocap) is matched by file name among them, and one that neither resolves
    nor matches is left out, since the files given select the clips.
    """
    path = Path(path)
    given: dict[str, list[Path]] = {}
    for bf in bvh_files or ():
        given.setdefault(Path(bf).name, []).append(Path(bf).resolve())
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise AnnotationError(f"cannot read annotation file: {e.strerror}", where=path) from None
    except UnicodeDecodeError as e:
        line = e.object[: e.start].count(b"\n") + 1
        raise AnnotationError("not a UTF-8 text (TOML) file", where=path, line=line) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        m = re.search(r"line (\d+)", str(e))
        msg = re.sub(r"\s*\(at (line \d+, column \d+|end of document)\)", "", str(e))
        line = int(m.group(1)) if m else max(1, len(text.splitlines()))  # "at end of document"
        raise AnnotationError(f"invalid TOML: {msg}", where=path, line=line) from None
    lines = _Lines(text)
    base = path.parent

    def err(msg: str, line: int | None) -> AnnotationError:
        return AnnotationError(msg, where=path, line=line)

    for key in data:
        if key not in ("library", "clip"):
            raise err(f"unknown top-level key {key!r} (expected [library] and [[clip]])", lines.keys.get(("top", key)))
    lib = data.get("library", {})
    if not isinstance(lib, dict):
        raise err("'library' must be a table", lines.keys.get(("top", "library")))
    for key in lib:
        if key not in _LIBRARY_KEYS:
            raise err(f"unknown [library] key {key!r}", lines.keys.get(("library", key)))
    fps = lib.get("fps")
    if fps is not None and (not isinstance(fps, int | float) or isinstance(fps, bool) or fps <= 0):
        raise err(f"[library] fps must be a positive number, got {fps!r}", lines.keys.get(("library", "fps")))
    thr = lib.get("pose_threshold")
    if thr is not None and (not isinstance(thr, int | float) or isinstance(thr, bool) or thr <= 0):
        raise err(f"[library] pose_threshold must be a positive number, got {thr!r}",
                  lines.keys.get(("library", "pose_threshold")))
    raw_clips = data.get("clip", [])
    if not isinstance(raw_clips, list) or not raw_clips:
        raise err("no [[clip]] tables", None)
    if not all(isinstance(rc, dict) for rc in raw_clips):
        raise err("'clip' must be an array of tables ([[clip]]), not a value", lines.keys.get(("top", "clip")))
    ann = Annotations(
        fps=float(fps) if fps is not None else None,
        length_units=lib.get("units"),
        pose_threshold=float(thr) if thr is not None else None,
        path=path,
    )
    seen: dict[str, int] = {}
    for i, rc in enumerate(raw_clips):
        where = f"clip {i + 1}"
        for key in rc:
            if key not in _CLIP_KEYS:
                raise err(f"{where}: unknown key {key!r} (expected {', '.join(sorted(_CLIP_KEYS))})",
                          lines.of_clip(i, key))
        f = rc.get("file")
        if not isinstance(f, str) or not f:
            raise err(f"{where}: 'file' (path to a BVH, relative to this file) is required", lines.of_clip(i, "file"))
        resolved = (base / f).resolve()
        name = rc.get("name")
        if name is not None and (not isinstance(name, str) or not name):
            raise err(f"{where}: 'name' must be a non-empty string", lines.of_clip(i, "name"))
        if not resolved.is_file() and bvh_files is not None:
            matches = sorted(set(given.get(Path(f).name, [])))
            if len(matches) > 1:
                raise err(f"clip {i + 1}: {f} not found, and several given BVH files are named {Path(f).name}: "
                          f"{', '.join(map(str, matches))}", lines.of_clip(i, "file"))
            if not matches:
                continue  # not among the files given: not selected
            resolved = matches[0]
        spec = ClipSpec(file=resolved, name=name, length_units=rc.get("units"), line=lines.of_clip(i))
        where = f"clip {spec.clip_name!r}"
        if not resolved.is_file():
            raise err(f"{where}: file not found: {f} (resolved to {resolved})", lines.of_clip(i, "file"))
        if spec.clip_name in seen:
            raise err(f"{where}: duplicate clip name (first at line {seen[spec.clip_name]})", lines.of_clip(i))
        seen[spec.clip_name] = lines.of_clip(i) or 0
        raw_units = rc.get("unit", [])
        if not isinstance(raw_units, list):
            raise err(f"{where}: 'unit' must be an array of tables ([[clip.unit]])", lines.of_clip(i, "unit"))
        for k, ru in enumerate(raw_units):
            uw = f"{where} unit {k + 1}"
            if not isinstance(ru, dict):
                raise err(f"{uw}: must be a table ([[clip.unit]]), got {ru!r}", lines.of_clip(i, "unit"))
            for key in ru:
                if key not in _UNIT_KEYS:
                    raise err(f"{uw}: unknown key {key!r} (expected {', '.join(sorted(_UNIT_KEYS))})",
                              lines.of_unit(i, k, key))
            label = ru.get("label")
            if not isinstance(label, str) or not label:
                raise err(f"{uw}: 'label' is required", lines.of_unit(i, k, "label"))
            uw = f"{where} unit {k + 1} ({label})"
            fr = ru.get("frames")
            if not (isinstance(fr, list) and len(fr) == 2 and all(_is_int(x) for x in fr)):
                raise err(f"{uw}: 'frames' must be [start, end] integers, got {fr!r}", lines.of_unit(i, k, "frames"))
            if fr[0] < 0:
                raise err(f"{uw}: frames {fr} start before frame 0", lines.of_unit(i, k, "frames"))
            if fr[0] >= fr[1]:
                raise err(f"{uw}: frames {fr} reversed or empty (need start < end)", lines.of_unit(i, k, "frames"))
            kf = ru.get("key_frame")
            if kf is not None and (not _is_int(kf) or not fr[0] <= kf <= fr[1]):
                raise err(f"{uw}: key_frame {kf!r} outside the unit's frames {fr}", lines.of_unit(i, k, "key_frame"))
            eff = ru.get("effector")
            if eff is not None and (not isinstance(eff, str) or not eff):
                raise err(f"{uw}: 'effector' must be a joint name or role", lines.of_unit(i, k, "effector"))
            uname = ru.get("name")
            if uname is not None and (not isinstance(uname, str) or not uname):
                raise err(f"{uw}: 'name' must be a non-empty string", lines.of_unit(i, k, "name"))
            spec.unit_specs.append(
                UnitSpec(label=label, frames=(fr[0], fr[1]), effector=eff, key_frame=kf, name=uname,
                         line=lines.of_unit(i, k))
            )
        ann.clips.append(spec)
    return ann


def write_annotations(annotations: Annotations, path: str | Path) -> None:
    """Write ``annotations`` as TOML; files are written relative to ``path``'s folder."""
    path = Path(path)
    base = path.resolve().parent
    doc: dict = {}
    lib = {k: v for k, v in (("fps", annotations.fps), ("units", annotations.length_units),
                             ("pose_threshold", annotations.pose_threshold)) if v is not None}
    if lib:
        doc["library"] = lib
    clips = []
    for c in annotations.clips:
        try:
            rel = Path(os.path.relpath(c.file, base)).as_posix()
        except ValueError:  # another drive on Windows
            rel = Path(c.file).as_posix()
        entry: dict = {"file": rel}
        if c.name:
            entry["name"] = c.name
        if c.length_units:
            entry["units"] = c.length_units
        units = []
        for u in c.unit_specs:
            e: dict = {"label": u.label, "frames": [int(u.frames[0]), int(u.frames[1])]}
            if u.effector:
                e["effector"] = u.effector
            if u.key_frame is not None:
                e["key_frame"] = int(u.key_frame)
            if u.name:
                e["name"] = u.name
            units.append(e)
        if units:
            entry["unit"] = units
        clips.append(entry)
    doc["clip"] = clips
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("# usdinteract annotation file (see usdinteract.actions.annotations)\n" + tomli_w.dumps(doc),
                   encoding="utf-8")
    os.replace(tmp, path)


def bvh_timing(path: str | Path) -> tuple[int, float]:
    """(frame count, frames per second) from a BVH header, without parsing the motion."""
    frames = fps = None
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            s = line.strip()
            if s.startswith("Frames:"):
                frames = int(s.split(":", 1)[1])
            elif s.startswith("Frame Time:"):
                ft = float(s.split(":", 1)[1])
                fps = 1.0 / ft if ft > 0 else None
                break
    if frames is None or fps is None:
        raise AnnotationError("not a BVH file (no 'Frames:'/'Frame Time:' lines)", where=path)
    return frames, fps


def load_annotated_clips(
    path: str | Path,
    fps: float | None = None,
    *,
    annotations: Annotations | None = None,
    progress: bool = False,
    roles: RoleMap | None = None,
) -> tuple[dict[str, MotionClip], list[ActionUnit]]:
    """Read the annotated BVHs (resampled to ``fps``) and their units in library frames.

    ``fps`` defaults to the file's ``[library] fps``, else 30; ``roles``
    overrides the inferred joint roles. Frames out of the source range and
    unknown effectors raise AnnotationError at the offending line.
    """
    from ..motion.bvh import read_bvh

    ann = annotations or read_annotations(path)
    path = Path(path)
    fps = float(fps or ann.fps or 30.0)
    clips: dict[str, MotionClip] = {}
    units: list[ActionUnit] = []
    used: set[str] = set()
    for cs in tqdm(ann.clips, desc="reading BVH", unit="clip", disable=not progress or len(ann.clips) < 4):
        name = cs.clip_name
        try:
            clip = read_bvh(cs.file, fps=fps, units=cs.length_units or ann.length_units or "auto", name=name,
                            roles=roles, lenient=True)
        except UsdInteractError:
            raise
        except Exception as e:  # a reader bug should still say which clip
            raise AnnotationError(f"clip {name!r}: cannot read {cs.file}: {e}", where=path, line=cs.line) from e
        clip.name = name
        if "source_fps" in clip.meta and "source_frames" in clip.meta:
            src_frames, src_fps = int(clip.meta["source_frames"]), float(clip.meta["source_fps"])
        else:
            src_frames, src_fps = bvh_timing(cs.file)
        scale = fps / src_fps
        counts: dict[str, int] = {}
        for k, us in enumerate(cs.unit_specs):
            uw = f"clip {name!r} unit {k + 1} ({us.label})"
            a, b = us.frames
            if b >= src_frames:
                raise AnnotationError(f"{uw}: frames [{a}, {b}] beyond the clip's last frame {src_frames - 1}",
                                      where=path, line=us.line)
            if us.effector is not None:
                try:
                    clip.skeleton.index(us.effector)
                except KeyError:
                    raise AnnotationError(
                        f"{uw}: unknown effector {us.effector!r} (not a joint or role of {cs.file.name})",
                        where=path, line=us.line) from None
            last = clip.num_frames - 1
            la, lb = min(round(a * scale), last), min(round(b * scale), last)
            counts[us.label] = counts.get(us.label, 0) + 1
            uname = us.name or f"{name}_{identifier(us.label)}_{counts[us.label]:02d}"
            if uname in used:
                raise AnnotationError(f"{uw}: duplicate unit name {uname!r}", where=path, line=us.line)
            used.add(uname)
            units.append(ActionUnit(
                name=uname, label=us.label, clip=name, start=la, end=lb,
                key_frame=None if us.key_frame is None else min(round(us.key_frame * scale), lb),
                effector=us.effector,
            ))
        clips[name] = clip
    return clips, units
