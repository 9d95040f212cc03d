"""BVH reader: hierarchy + motion -> MotionClip in metres, Y up, at the library rate.

The HIERARCHY section is small and parsed token by token (keeping line numbers
for errors); the MOTION block is parsed in one numpy call and only re-read line
by line when that fails, to name the offending line.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import BvhError
from .clip import MotionClip
from .quat import qmul
from .resample import resample, snap_fps
from .rest import choose_rest_pose
from .roles import RoleMap, apply_role_map, read_role_map, roles_from_motion
from .skeleton import Skeleton
from .units import resolve_units

_CHANNELS = {
    "xposition": ("pos", 0), "yposition": ("pos", 1), "zposition": ("pos", 2),
    "xrotation": ("rot", "X"), "yrotation": ("rot", "Y"), "zrotation": ("rot", "Z"),
}
_FRAMES_RE = re.compile(r"^\s*frames\s*:\s*(\S*)\s*$", re.IGNORECASE)
_FRAME_TIME_RE = re.compile(r"^\s*frame\s+time\s*:\s*(\S*)\s*$", re.IGNORECASE)
ROOT_POSITION_MODES = ("auto", "absolute", "relative")


@dataclass
class BvhJoint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[str] = field(default_factory=list)
    line: int = 0
    channels_line: int = 0
    end_site: np.ndarray | None = None


@dataclass
class BvhData:
    """Raw BVH content in file units: joints parents first, motion (F, C) values."""

    path: str
    joints: list[BvhJoint]
    frame_time: float
    motion: np.ndarray
    motion_line: int = 0

    @property
    def num_channels(self) -> int:
        return sum(len(j.channels) for j in self.joints)

    def channel_columns(self) -> list[np.ndarray]:
        """Column indices of each joint's channels in ``motion``."""
        cols, c = [], 0
        for j in self.joints:
            cols.append(np.arange(c, c + len(j.channels)))
            c += len(j.channels)
        return cols


# --- text level -----------------------------------------------------------
def _decode(data: bytes, path: str) -> str:
    if not data.strip():
        raise BvhError("empty file", path, 1)
    nul = data.find(b"\x00")
    if nul >= 0:
        raise BvhError("binary data (NUL byte), not a BVH text file", path, data.count(b"\n", 0, nul) + 1)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise BvhError(
            f"not UTF-8 text (byte 0x{data[e.start]:02x}), not a BVH text file",
            path, data.count(b"\n", 0, e.start) + 1,
        ) from None
    return text


def _split_lines(text: str) -> list[str]:
    # CRLF and lone CR both end a line; str.splitlines would also split on \x0b etc.
    return text.replace("\r\n", "\n").replace("\r", "\n").split("\n")


def _number(tok: str, path: str, line: int, what: str) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise BvhError(f"bad {what} {tok!r}", path, line) from None
    if not math.isfinite(v):
        raise BvhError(f"non-finite {what} {tok!r}", path, line)
    return v


def _parse_hierarchy(lines: list[str], path: str) -> tuple[list[BvhJoint], int]:
    """Joints parents first and the 0-based index of the MOTION line."""
    toks: list[tuple[str, int]] = []
    motion_at = -1
    for i, ln in enumerate(lines):
        words = ln.split()
        if words and words[0].upper() == "MOTION":
            motion_at = i
            break
        toks.extend((w, i + 1) for w in words)
    last_line = motion_at + 1 if motion_at >= 0 else max(len(lines), 1)
    if not toks or toks[0][0].upper() != "HIERARCHY":
        where = toks[0][1] if toks else last_line
        raise BvhError("missing HIERARCHY (expected as the first word)", path, where)

    joints: list[BvhJoint] = []
    stack: list[int] = []  # joint index per open brace; -2 marks an End Site
    pending: BvhJoint | None = None  # joint/end site waiting for its '{'
    pending_end: int | None = None  # parent of a pending End Site
    k, n = 1, len(toks)

    def need(count: int, line: int, what: str) -> list[str]:
        nonlocal k
        if k + count > n:
            raise BvhError(f"unexpected end of hierarchy in {what}", path, line)
        vals = [t for t, _ in toks[k:k + count]]
        k += count
        return vals

    def take_name(line: int, kw: str) -> str:
        # a name is the rest of its line ("JOINT Left Arm {" is legal in the wild)
        nonlocal k
        parts = []
        while k < n and toks[k][1] == line and toks[k][0] != "{":
            parts.append(toks[k][0])
            k += 1
        if not parts:
            raise BvhError(f"{kw} without a name", path, line)
        return " ".join(parts)

    while k < n:
        tok, line = toks[k]
        k += 1
        up = tok.upper()
        if up in ("ROOT", "JOINT"):
            if pending is not None or pending_end is not None:
                raise BvhError(f"{up} before '{{'", path, line)
            if up == "ROOT" and (stack or joints):
                raise BvhError("a second ROOT (or ROOT inside a joint) is not supported", path, line)
            if up == "JOINT" and (not stack or stack[-1] < 0):
                raise BvhError("JOINT outside a joint's braces", path, line)
            name = take_name(line, up)
            parent = stack[-1] if stack else -1
            pending = BvhJoint(name=name, parent=parent, offset=np.zeros(3), line=line)
        elif up == "END":
            if k < n and toks[k][0].upper() == "SITE":
                k += 1
            if not stack or stack[-1] < 0 or pending is not None:
                raise BvhError("End Site outside a joint's braces", path, line)
            pending_end = stack[-1]
        elif tok == "{":
            if pending is not None:
                joints.append(pending)
                stack.append(len(joints) - 1)
                pending = None
            elif pending_end is not None:
                stack.append(-2 - pending_end)  # End Site of joint pending_end
                joints[pending_end].end_site = np.zeros(3)
                pending_end = None
            else:
                raise BvhError("'{' without ROOT, JOINT or End Site", path, line)
        elif tok == "}":
            if not stack:
                raise BvhError("unbalanced '}'", path, line)
            stack.pop()
            if not stack:
                # the root closed: anything but MOTION after it is an error
                if k < n:
                    what = "unbalanced '}'" if toks[k][0] == "}" else f"unexpected {toks[k][0]!r}"
                    raise BvhError(f"{what} after the ROOT joint closed", path, toks[k][1])
        elif up == "OFFSET":
            vals = need(3, line, "OFFSET")
            off = np.array([_number(v, path, line, "OFFSET value") for v in vals])
            if not stack:
                raise BvhError("OFFSET outside braces", path, line)
            top = stack[-1]
            if top < 0:
                joints[-2 - top].end_site = off
            else:
                joints[top].offset = off
        elif up == "CHANNELS":
            if not stack or stack[-1] < 0:
                raise BvhError("CHANNELS outside a joint", path, line)
            (cnt,) = need(1, line, "CHANNELS")
            if not cnt.isdigit():
                raise BvhError(f"bad channel count {cnt!r}", path, line)
            names = need(int(cnt), line, "CHANNELS")
            for c in names:
                if c.lower() not in _CHANNELS:
                    raise BvhError(
                        f"unknown channel {c!r} (expected X/Y/Z position/rotation)", path, line
                    )
            if len({c.lower() for c in names}) != len(names):
                raise BvhError("duplicate channel", path, line)
            j = joints[stack[-1]]
            if j.channels:
                raise BvhError(f"second CHANNELS line for joint {j.name!r}", path, line)
            j.channels = names
            j.channels_line = line
        else:
            raise BvhError(f"unexpected {tok!r} in HIERARCHY", path, line)
    if stack or pending is not None or pending_end is not None:
        raise BvhError("unbalanced braces: HIERARCHY ends with an unclosed '{'", path, last_line)
    if not joints:
        raise BvhError("no ROOT joint in HIERARCHY", path, last_line)
    if motion_at < 0:
        raise BvhError("missing MOTION section", path, max(len(lines), 1))
    return joints, motion_at


def _motion_header(lines: list[str], start: int, path: str) -> tuple[int, float, int]:
    """(frame count, frame time, 0-based index of the first frame line) after MOTION."""
    i = start + 1
    vals: list[tuple[str, int]] = []
    for regex, what in ((_FRAMES_RE, "Frames:"), (_FRAME_TIME_RE, "Frame Time:")):
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise BvhError(f"missing {what} line after MOTION", path, max(len(lines), 1))
        m = regex.match(lines[i])
        if not m:
            raise BvhError(f"expected {what!r}, got {lines[i].strip()[:40]!r}", path, i + 1)
        vals.append((m.group(1), i + 1))
        i += 1
    (ftok, fline), (ttok, tline) = vals
    if not ftok.isdigit():
        raise BvhError(f"bad frame count {ftok!r}", path, fline)
    frames = int(ftok)
    if frames < 1:
        raise BvhError("Frames: 0, the clip has no motion", path, fline)
    try:
        ft = float(ttok)
    except ValueError:
        raise BvhError(f"bad frame time {ttok!r}", path, tline) from None
    if not math.isfinite(ft) or ft <= 0.0:
        raise BvhError(f"frame time must be a positive number of seconds, got {ttok!r}", path, tline)
    return frames, ft, i


class BvhWarning(UserWarning):
    """A BVH the reader accepts but whose header disagrees with its data (``str``: "FILE:LINE: message")."""

    def __init__(self, message: str, where: str, line: int) -> None:
        self.message, self.where, self.line = message, where, line
        super().__init__(f"{where}:{line}: {message}")


def _frame_count_ok(declared: int, present: int, lenient: bool) -> bool:
    """Whether ``present`` complete frame lines may stand for ``Frames: declared``.

    Lenient reading follows what other tools accept: Blender reads every
    frame line there is and assimp ignores lines past the count, so any
    number of extra lines reads; one line short is an exporter counting the
    last frame's index, while more missing lines is a truncated file.
    """
    return present == declared or (lenient and (present > declared or present == declared - 1))


def _warn_frame_count(declared: int, present: int, line: int, path: str) -> None:
    what = f"reading all {present}" if present > declared else f"reading the {present} present"
    warnings.warn(BvhWarning(f"Frames: {declared} but {present} frame lines; {what}", path, line), stacklevel=4)


def _motion_slow(lines: list[str], first: int, frames: int, nch: int, path: str, lenient: bool = False) -> np.ndarray:
    """Line-by-line reading, only to name the line the fast path could not read."""
    rows: list[list[float]] = []
    last = first  # 1-based number of the last frame line seen
    extra = 0  # 1-based number of the first frame line past Frames:
    for i in range(first, len(lines)):
        words = lines[i].split()
        if not words:
            continue
        if len(rows) == frames:
            if not lenient:
                raise BvhError(f"more frame lines than Frames: {frames}", path, i + 1)
            extra = extra or i + 1
        if len(words) != nch:
            raise BvhError(f"frame line has {len(words)} values, the hierarchy has {nch} channels", path, i + 1)
        row = []
        for w in words:
            try:
                row.append(float(w))
            except ValueError:
                raise BvhError(f"bad number {w!r} in frame {len(rows)}", path, i + 1) from None
        if not all(map(math.isfinite, row)):
            raise BvhError(f"non-finite value in frame {len(rows)}", path, i + 1)
        rows.append(row)
        last = i + 1
    if not _frame_count_ok(frames, len(rows), lenient):
        raise BvhError(f"truncated MOTION: Frames: {frames} but only {len(rows)} frame lines", path, last + 1)
    if len(rows) != frames:
        _warn_frame_count(frames, len(rows), extra or last + 1, path)
    return np.array(rows, dtype=np.float64).reshape(len(rows), nch)


def _parse_motion(
    text: str, lines: list[str], first: int, frames: int, nch: int, path: str, lenient: bool = False
) -> np.ndarray:
    block = "\n".join(lines[first:])
    if nch == 0:
        if block.strip():
            return _motion_slow(lines, first, frames, nch, path, lenient)
        return np.zeros((frames, 0))
    try:
        values = np.fromstring(block, dtype=np.float64, sep=" ")
    except ValueError:
        values = None
    if values is None or values.size % nch or not np.isfinite(values).all():
        return _motion_slow(lines, first, frames, nch, path, lenient)
    present = values.size // nch
    if not _frame_count_ok(frames, present, lenient):
        return _motion_slow(lines, first, frames, nch, path, lenient)
    # equal totals can hide a short line next to a long one: check values per line
    raw = np.frombuffer(block.encode("ascii", "replace"), dtype=np.uint8)
    space = (raw == 32) | (raw == 9) | (raw == 10) | (raw == 11) | (raw == 12)
    starts = np.flatnonzero(~space & np.concatenate(([True], space[:-1])))
    line_of = np.searchsorted(np.flatnonzero(raw == 10), starts)
    per_line = np.bincount(line_of, minlength=1)
    frame_lines = np.flatnonzero(per_line)
    if frame_lines.size != present or np.any(per_line[frame_lines] != nch):
        return _motion_slow(lines, first, frames, nch, path, lenient)
    if present != frames:
        # the first line past the count, or the line after the last frame
        at = frame_lines[frames] if present > frames else frame_lines[-1] + 1
        _warn_frame_count(frames, present, first + 1 + int(at), path)
    return values.reshape(present, nch)


def parse_bvh_text(text: str, path: str = "<string>", *, lenient: bool = False) -> BvhData:
    """Parse BVH text into joints (file units) and the (F, C) motion array.

    ``lenient``: a ``Frames:`` count that disagrees with the frame lines the
    way exporters get it wrong (extra lines, one line short) reads the frame
    lines present, with a :class:`BvhWarning` naming file and line; otherwise
    (and always for partial or malformed lines) a BvhError.
    """
    if not text.strip():
        raise BvhError("empty file", path, 1)
    if "\x00" in text:
        raise BvhError("binary data (NUL byte), not a BVH text file", path, text.count("\n", 0, text.index("\x00")) + 1)
    lines = _split_lines(text)
    joints, motion_at = _parse_hierarchy(lines, path)
    frames, ft, first = _motion_header(lines, motion_at, path)
    nch = sum(len(j.channels) for j in joints)
    motion = _parse_motion(text, lines, first, frames, nch, path, lenient)
    return BvhData(path=path, joints=joints, frame_time=ft, motion=motion, motion_line=motion_at + 1)


# --- clip level -----------------------------------------------------------
def _skeleton(data: BvhData, name: str) -> Skeleton:
    names = [j.name for j in data.joints]
    if len(set(names)) != len(names):
        dup = next(j for i, j in enumerate(data.joints) if j.name in names[:i])
        raise BvhError(f"duplicate joint name {dup.name!r}", data.path, dup.line)
    return Skeleton(
        joint_names=names,
        parents=np.array([j.parent for j in data.joints]),
        offsets=np.array([j.offset for j in data.joints]),
        end_sites={i: j.end_site.copy() for i, j in enumerate(data.joints) if j.end_site is not None},
        name=name,
    )


def _detect_root_mode(data: BvhData, skeleton: Skeleton) -> str:
    """'relative' when the root's OFFSET holds the hip height and its Y channel hovers near 0."""
    root = data.joints[0]
    chans = [c.lower() for c in root.channels]
    if "yposition" not in chans:
        return "absolute"
    off_y = float(root.offset[1])
    height = skeleton.standing_height()
    if not abs(off_y) > 0.25 * height:
        return "absolute"
    y = data.motion[:, data.channel_columns()[0][chans.index("yposition")]]
    # absolute data keeps the hips near OFFSET height; relative data is a small delta around 0
    return "relative" if float(np.median(np.abs(y))) < 0.25 * abs(off_y) else "absolute"


_AXIS = {"X": 0, "Y": 1, "Z": 2}


def euler_to_quat(axes: str, degrees: np.ndarray) -> np.ndarray:
    """(N, k) intrinsic Euler angles in degrees, axes like "ZXY", to (N, 4) x, y, z, w quaternions.

    Same result as ``Rotation.from_euler(axes, degrees, degrees=True).as_quat()``
    (checked in the tests) but ~20x faster: scipy 1.17's from_euler costs ~2 us
    per rotation, which made it the bulk of a BVH import.
    """
    half = np.radians(np.asarray(degrees, dtype=np.float64)) * 0.5
    c, s = np.cos(half), np.sin(half)
    q = np.zeros((half.shape[0], 4))
    q[:, 3] = 1.0
    for i, ax in enumerate(axes):
        # q <- q * q_axis (intrinsic: later axes act in the already rotated frame)
        e = np.zeros((half.shape[0], 4))
        e[:, _AXIS[ax]] = s[:, i]
        e[:, 3] = c[:, i]
        q = qmul(q, e)
    return q


def _local_transforms(data: BvhData, root_mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (F, J, 4) and translations (F, J, 3) in file units."""
    nf, nj = data.motion.shape[0], len(data.joints)
    rot = np.empty((nf, nj, 4))
    rot[:] = (0.0, 0.0, 0.0, 1.0)
    trans = np.empty((nf, nj, 3))
    by_order: dict[str, tuple[list[int], list[list[int]]]] = {}
    for j, (joint, cols) in enumerate(zip(data.joints, data.channel_columns(), strict=True)):
        axes, rcols = "", []
        trans[:, j] = joint.offset
        for c, col in zip(joint.channels, cols, strict=True):
            kind, ax = _CHANNELS[c.lower()]
            if kind == "rot":
                axes += ax
                rcols.append(int(col))
            elif j == 0 and root_mode == "relative":
                trans[:, j, ax] = joint.offset[ax] + data.motion[:, col]
            else:
                # position channels replace the OFFSET (standard BVH, and Bandai's child joints)
                trans[:, j, ax] = data.motion[:, col]
        if axes:
            group = by_order.setdefault(axes, ([], []))
            group[0].append(j)
            group[1].append(rcols)
    # one scipy call per channel order (usually one for the whole skeleton): scipy's
    # per-call overhead dominates at BVH sizes
    for axes, (js, rcols) in by_order.items():
        angles = data.motion[:, np.array(rcols)]  # (F, Jg, len(axes))
        # BVH Euler angles are intrinsic in the listed order: R = R_c1 R_c2 R_c3
        q = euler_to_quat(axes, angles.reshape(-1, len(axes)))
        rot[:, js] = q.reshape(nf, len(js), 4)
    return rot, trans


def clip_from_bvh_data(
    data: BvhData,
    *,
    fps: float | None = 30.0,
    units: str | float = "auto",
    root_position: str = "auto",
    name: str | None = None,
    roles: RoleMap | str | Path | None = None,
) -> MotionClip:
    """Turn parsed BVH data into a MotionClip (see ``read_bvh``)."""
    if root_position not in ROOT_POSITION_MODES:
        raise ValueError(f"root_position must be one of {', '.join(ROOT_POSITION_MODES)}, got {root_position!r}")
    role_map = roles if isinstance(roles, RoleMap) or roles is None else read_role_map(roles)
    clip_name = name if name is not None else Path(data.path).stem
    skel_file = _skeleton(data, clip_name)
    skel_file.roles = apply_role_map(skel_file.roles, skel_file.joint_names, skel_file.parents, role_map, data.path)
    unit_name, scale = resolve_units(units, skel_file)
    mode = _detect_root_mode(data, skel_file) if root_position == "auto" else root_position
    rot, trans = _local_transforms(data, mode)
    # roles the names leave open take left and right from real poses of the take
    skel_file.roles = apply_role_map(roles_from_motion(skel_file, rot, trans), skel_file.joint_names,
                                     skel_file.parents, role_map, data.path)
    trans *= scale
    skel = skel_file.scaled(scale)
    rest_rot, rest_trans = choose_rest_pose(skel, rot, trans)
    skel.rest_rotations, skel.rest_translations = rest_rot, rest_trans
    src_fps = snap_fps(1.0 / data.frame_time)
    clip = MotionClip(
        name=clip_name, skeleton=skel, rotations=rot, translations=trans, fps=src_fps, source=data.path,
        meta={
            "source_fps": src_fps, "source_frame_time": data.frame_time, "source_frames": int(rot.shape[0]),
            "units": unit_name, "scale": scale, "root_position": mode,
            "root_position_requested": root_position,
        },
    )
    if fps is not None:
        clip = resample(clip, float(fps))
    return clip


def read_bvh(
    path: str | Path,
    *,
    fps: float | None = 30.0,
    units: str | float = "auto",
    root_position: str = "auto",
    name: str | None = None,
    roles: RoleMap | str | Path | None = None,
    lenient: bool = False,
) -> MotionClip:
    """Read a BVH file as a clip in metres, Y up, resampled to ``fps`` (None keeps the source rate).

    ``units``: "auto" (from the skeleton's standing height), a name in
    ``UNIT_SCALES`` or metres per file unit. ``root_position``: "auto",
    "absolute" (root position channels replace its OFFSET, the standard) or
    "relative" (added to it). The skeleton's rest pose is a standing pose (see
    ``choose_rest_pose``). ``roles``: a role map (file or :class:`RoleMap`)
    overriding the inferred joint roles. ``lenient``: accept a ``Frames:``
    count off the way exporters write it (see ``parse_bvh_text``), warning.
    Malformed files raise ``BvhError`` naming file:line.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise BvhError(f"cannot read: {e.strerror or e}", path) from None
    data = parse_bvh_text(_decode(raw, str(path)), str(path), lenient=lenient)
    return clip_from_bvh_data(data, fps=fps, units=units, root_position=root_position, name=name, roles=roles)
