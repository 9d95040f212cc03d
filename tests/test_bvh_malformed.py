"""Malformed BVH: one-line BvhError "FILE:LINE: message" with the right 1-based line."""

from __future__ import annotations

from pathlib import Path

import pytest

from usdinteract.errors import BvhError
from usdinteract.motion import read_bvh

GOOD = """HIERARCHY
ROOT Hips
{
  OFFSET 0 90 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 20 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 10 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 90 0 0 0 0 1 2 3
0 91 0 0 0 0 1 2 3
0 92 0 0 0 0 1 2 3
"""
# line numbers in GOOD: CHANNELS of Spine = 9, MOTION = 16, Frames = 17, Frame Time = 18, frames 19..21


def fail(tmp_path: Path, data: str | bytes) -> BvhError:
    p = tmp_path / "bad.bvh"
    p.write_bytes(data.encode() if isinstance(data, str) else data)
    with pytest.raises(BvhError) as info:
        read_bvh(p, fps=None)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{p}:{info.value.line}: ")
    return info.value


def lines_replaced(n: int, new: str) -> str:
    ls = GOOD.split("\n")
    ls[n - 1] = new
    return "\n".join(ls)


def test_good_file_reads(tmp_path: Path) -> None:
    p = tmp_path / "good.bvh"
    p.write_text(GOOD)
    clip = read_bvh(p, fps=None, units="cm")
    assert clip.num_frames == 3 and clip.translations[:, 0, 1] == pytest.approx([0.9, 0.91, 0.92])


def test_empty_file(tmp_path: Path) -> None:
    assert fail(tmp_path, "").line == 1
    assert fail(tmp_path, "  \n\n").line == 1


def test_nul_bytes(tmp_path: Path) -> None:
    e = fail(tmp_path, GOOD.replace("JOINT Spine", "JOINT Sp\x00ine"))
    assert e.line == 6 and "binary" in e.message


def test_binary_junk_at_start(tmp_path: Path) -> None:
    assert fail(tmp_path, bytes(range(256)) * 4).line == 1


def test_non_utf8(tmp_path: Path) -> None:
    e = fail(tmp_path, GOOD.encode().replace(b"Spine", b"Sp\xffine"))
    assert e.line == 6 and "UTF-8" in e.message


def test_truncated_motion(tmp_path: Path) -> None:
    text = "\n".join(GOOD.split("\n")[:20]) + "\n"  # frame lines 19, 20 only
    e = fail(tmp_path, text)
    assert e.line == 21 and "truncated" in e.message


def test_wrong_value_count(tmp_path: Path) -> None:
    e = fail(tmp_path, lines_replaced(20, "0 91 0 0 0 0 1 2"))
    assert e.line == 20 and "8 values" in e.message


def test_short_and_long_lines_same_total(tmp_path: Path) -> None:
    # totals match, so only the per-line check catches it
    text = lines_replaced(19, "0 90 0 0 0 0 1 2 3 4")
    text = "\n".join(ln if i != 20 else "0 91 0 0 0 0 1 2" for i, ln in enumerate(text.split("\n"), 1))
    assert fail(tmp_path, text).line == 19


def test_unknown_channel(tmp_path: Path) -> None:
    e = fail(tmp_path, lines_replaced(9, "    CHANNELS 3 Zrotation Wrotation Yrotation"))
    assert e.line == 9 and "Wrotation" in e.message


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite(tmp_path: Path, bad: str) -> None:
    e = fail(tmp_path, lines_replaced(21, f"0 92 0 0 {bad} 0 1 2 3"))
    assert e.line == 21 and "non-finite" in e.message


def test_bad_number(tmp_path: Path) -> None:
    assert fail(tmp_path, lines_replaced(20, "0 91 0 0 0 0 1 2 x3")).line == 20


def test_extra_closing_brace(tmp_path: Path) -> None:
    # an extra '}' on line 15 closes the ROOT early: the ROOT's own '}' (now line 16) is the stray one
    e = fail(tmp_path, lines_replaced(14, "  }\n  }"))
    assert e.line == 16 and "unbalanced" in e.message


def test_unclosed_brace(tmp_path: Path) -> None:
    e = fail(tmp_path, lines_replaced(15, ""))  # ROOT never closed; found at MOTION
    assert e.line == 16 and "unbalanced" in e.message


def test_unclosed_brace_no_motion(tmp_path: Path) -> None:
    text = "\n".join(GOOD.split("\n")[:13])  # stops inside the End Site, 13 lines
    assert fail(tmp_path, text).line == 13


def test_missing_hierarchy(tmp_path: Path) -> None:
    assert fail(tmp_path, "\n" + GOOD.replace("HIERARCHY\n", "")).line == 2


def test_missing_motion(tmp_path: Path) -> None:
    text = "\n".join(GOOD.split("\n")[:15]) + "\n"
    e = fail(tmp_path, text)
    assert "MOTION" in e.message and e.line == 16  # the text ends on (empty) line 16


@pytest.mark.parametrize("bad", ["Frames: x", "Frames: -3", "Frames: 0", "Frame: 3"])
def test_bad_frames(tmp_path: Path, bad: str) -> None:
    assert fail(tmp_path, lines_replaced(17, bad)).line == 17


@pytest.mark.parametrize("bad", ["Frame Time: 0", "Frame Time: -0.1", "Frame Time: abc", "Frame Time: nan"])
def test_bad_frame_time(tmp_path: Path, bad: str) -> None:
    assert fail(tmp_path, lines_replaced(18, bad)).line == 18


def test_more_frames_than_declared(tmp_path: Path) -> None:
    assert fail(tmp_path, GOOD + "0 93 0 0 0 0 1 2 3\n").line == 22


def test_bad_offset(tmp_path: Path) -> None:
    assert fail(tmp_path, lines_replaced(8, "    OFFSET 0 twenty 0")).line == 8


def test_crlf_line_numbers(tmp_path: Path) -> None:
    e = fail(tmp_path, lines_replaced(20, "0 91 0").replace("\n", "\r\n"))
    assert e.line == 20
