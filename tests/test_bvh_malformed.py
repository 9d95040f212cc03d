"""Malformed BVH: one-line BvhError "FILE:LINE: message" with the right 1-based line.

Each input is ``tests/data/bvh/hips_spine.bvh`` (lines: Spine CHANNELS 9, MOTION 16, Frames 17,
Frame Time 18, frames 19 to 21) broken in one way, stored under ``tests/data/bvh/malformed/``.
"""

from __future__ import annotations

import pytest
from helpers import DATA

from usdinteract.errors import BvhError
from usdinteract.motion import read_bvh

BVH = DATA / "bvh"


def fail(name: str) -> BvhError:
    p = BVH / "malformed" / f"{name}.bvh"
    with pytest.raises(BvhError) as info:
        read_bvh(p, fps=None)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{p}:{info.value.line}: ")
    return info.value


def test_good_file_reads() -> None:
    clip = read_bvh(BVH / "hips_spine.bvh", fps=None, units="cm")
    assert clip.num_frames == 3 and clip.translations[:, 0, 1] == pytest.approx([0.9, 0.91, 0.92])


def test_empty_file() -> None:
    assert fail("empty").line == 1
    assert fail("blank_lines").line == 1   # "  \n\n"


def test_nul_bytes() -> None:
    e = fail("nul_byte")                    # "JOINT Sp\0ine"
    assert e.line == 6 and "binary" in e.message


def test_binary_junk_at_start() -> None:
    assert fail("binary_junk").line == 1   # bytes 0..255, four times


def test_non_utf8() -> None:
    e = fail("non_utf8")                    # "Sp\xffine"
    assert e.line == 6 and "UTF-8" in e.message


def test_truncated_motion() -> None:
    e = fail("truncated_motion")            # frame lines 19, 20 only
    assert e.line == 21 and "truncated" in e.message


def test_wrong_value_count() -> None:
    e = fail("wrong_value_count")           # line 20 has 8 values
    assert e.line == 20 and "8 values" in e.message


def test_short_and_long_lines_same_total() -> None:
    # line 19 has 10 values, line 20 has 8: totals match, so only the per-line check catches it
    assert fail("short_and_long_lines").line == 19


def test_unknown_channel() -> None:
    e = fail("unknown_channel")             # line 9: CHANNELS 3 Zrotation Wrotation Yrotation
    assert e.line == 9 and "Wrotation" in e.message


@pytest.mark.parametrize("name", ["non_finite_nan", "non_finite_inf", "non_finite_neg_inf"])
def test_non_finite(name: str) -> None:
    e = fail(name)                          # line 21: nan, inf or -inf
    assert e.line == 21 and "non-finite" in e.message


def test_bad_number() -> None:
    assert fail("bad_number").line == 20   # "x3"


def test_extra_closing_brace() -> None:
    # an extra '}' on line 15 closes the ROOT early: the ROOT's own '}' (now line 16) is the stray one
    e = fail("extra_closing_brace")
    assert e.line == 16 and "unbalanced" in e.message


def test_unclosed_brace() -> None:
    e = fail("unclosed_brace")              # line 15 (the ROOT's '}') blank: found at MOTION
    assert e.line == 16 and "unbalanced" in e.message


def test_unclosed_brace_no_motion() -> None:
    assert fail("unclosed_brace_no_motion").line == 13   # stops inside the End Site, 13 lines


def test_missing_hierarchy() -> None:
    assert fail("missing_hierarchy").line == 2   # a blank line, then ROOT without HIERARCHY


def test_missing_motion() -> None:
    e = fail("missing_motion")              # the first 15 lines only
    assert "MOTION" in e.message and e.line == 16  # the text ends on (empty) line 16


@pytest.mark.parametrize("name", ["frames_not_a_number", "frames_negative", "frames_zero", "frames_misspelt"])
def test_bad_frames(name: str) -> None:
    assert fail(name).line == 17           # "Frames: x", "Frames: -3", "Frames: 0", "Frame: 3"


@pytest.mark.parametrize("name", ["frame_time_zero", "frame_time_negative", "frame_time_not_a_number",
                                  "frame_time_nan"])
def test_bad_frame_time(name: str) -> None:
    assert fail(name).line == 18           # "Frame Time: 0", "-0.1", "abc", "nan"


def test_more_frames_than_declared() -> None:
    assert fail("more_frames_than_declared").line == 22


def test_bad_offset() -> None:
    assert fail("bad_offset").line == 8    # "OFFSET 0 twenty 0"


def test_crlf_line_numbers() -> None:
    e = fail("crlf_short_line")             # CRLF line ends, line 20 has 3 values
    assert e.line == 20
