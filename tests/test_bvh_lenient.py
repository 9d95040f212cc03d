"""Lenient BVH frame counts: what exporters write (and Blender, assimp read) reads, with a one-line warning.

Built from ``tests/data/bvh/hips_spine.bvh`` (Frames on line 17, frames on lines 19 to 21) and
``humanoid_cm_120fps.bvh`` (Frames on line 82, 121 frames from line 84), changed in one way each.
The strict default stays as ``test_bvh_malformed`` expects; the library builders read leniently.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
from click.testing import CliRunner
from helpers import DATA

from usdinteract.actions.build import library_from_bvh
from usdinteract.cli import main
from usdinteract.errors import BvhError
from usdinteract.motion.bvh import BvhWarning, parse_bvh_text, read_bvh

BVH = DATA / "bvh"
FRAME = "0 9{} 0 0 0 0 1 2 3"


def _variant(tmp_path: Path, name: str, frames: int, lines: list[str], tail: str = "") -> Path:
    """hips_spine.bvh with ``Frames: frames`` and these frame lines."""
    head = (BVH / "hips_spine.bvh").read_text().split("\n")[:18]
    head[16] = f"Frames: {frames}"
    p = tmp_path / f"{name}.bvh"
    p.write_text("\n".join(head + lines) + "\n" + tail)
    return p


def _frames(n: int) -> list[str]:
    return [FRAME.format(k) for k in range(n)]


def _lenient(path: Path):
    with pytest.warns(BvhWarning) as rec:
        clip = read_bvh(path, fps=None, units="cm", lenient=True)
    assert len(rec) == 1
    return clip, rec[0].message


def test_one_extra_frame_line_reads_all(tmp_path: Path) -> None:
    """assimp's boxing take: Frames: 3069 over 3070 lines (Blender imports all 3070)."""
    p = _variant(tmp_path, "extra", 3, _frames(4))
    clip, w = _lenient(p)
    assert clip.num_frames == 4 and clip.translations[-1, 0, 1] == pytest.approx(0.93)
    assert (w.where, w.line) == (str(p), 22)
    assert str(w) == f"{p}:22: Frames: 3 but 4 frame lines; reading all 4"
    assert clip.meta["source_frames"] == 4
    with pytest.raises(BvhError, match="more frame lines than Frames: 3"):
        read_bvh(p, fps=None)  # strict by default


def test_many_extra_frame_lines_read_all(tmp_path: Path) -> None:
    clip, w = _lenient(_variant(tmp_path, "many", 1, _frames(9)))
    assert clip.num_frames == 9 and w.line == 20


def test_one_missing_frame_line_reads_the_rest(tmp_path: Path) -> None:
    """An exporter writing the last frame's index as the count."""
    p = _variant(tmp_path, "short", 4, _frames(3))
    clip, w = _lenient(p)
    assert clip.num_frames == 3
    assert str(w) == f"{p}:22: Frames: 4 but 3 frame lines; reading the 3 present"


def test_blank_and_crlf_lines_do_not_count(tmp_path: Path) -> None:
    p = _variant(tmp_path, "crlf", 2, ["", *_frames(3), "", "   "])
    p.write_bytes(p.read_bytes().replace(b"\n", b"\r\n"))
    clip, w = _lenient(p)
    assert clip.num_frames == 3 and w.line == 22


@pytest.mark.parametrize(("name", "frames", "lines", "line", "words"), [
    # two or more missing: a truncated file, as assimp says
    ("truncated", 5, _frames(3), 22, "truncated MOTION: Frames: 5 but only 3 frame lines"),
    # a partial last line (a file cut mid-write): Blender fails on it too
    ("partial", 3, _frames(2) + ["0 92 0 0"], 21, "frame line has 4 values"),
    ("partial_extra", 3, _frames(3) + ["0 93"], 22, "frame line has 2 values"),
    ("long_extra", 3, _frames(3) + [FRAME.format(3) + " 4"], 22, "frame line has 10 values"),
    ("bad_extra", 3, _frames(3) + ["0 93 0 0 0 0 1 2 x"], 22, "bad number 'x'"),
    ("nan_extra", 3, _frames(3) + ["0 93 0 0 0 0 1 2 nan"], 22, "non-finite"),
])
def test_what_other_readers_reject_stays_an_error(tmp_path: Path, name: str, frames: int, lines: list[str],
                                                  line: int, words: str) -> None:
    p = _variant(tmp_path, name, frames, lines)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # and no warning on the way
        with pytest.raises(BvhError) as info:
            read_bvh(p, fps=None, lenient=True)
    assert info.value.line == line and words in info.value.message, str(info.value)
    assert str(info.value).startswith(f"{p}:{line}: ")


def test_exact_count_warns_nothing(tmp_path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        data = parse_bvh_text((BVH / "hips_spine.bvh").read_text(), "x.bvh", lenient=True)
    assert data.motion.shape == (3, 9)


def _humanoid_extra(tmp_path: Path) -> Path:
    lines = (BVH / "humanoid_cm_120fps.bvh").read_text().rstrip("\n").split("\n")
    assert lines[81] == "Frames: 121"
    p = tmp_path / "boxing.bvh"
    p.write_text("\n".join(lines + [lines[-1]]) + "\n")
    return p


def test_library_build_reads_leniently(tmp_path: Path) -> None:
    p = _humanoid_extra(tmp_path)
    with pytest.warns(BvhWarning, match=r"boxing.bvh:205: Frames: 121 but 122 frame lines"):
        lib = library_from_bvh([p], auto=True)
    clip = next(iter(lib.clips.values()))
    assert clip.meta["source_frames"] == 122


def test_cli_prints_the_warning_as_one_line(tmp_path: Path) -> None:
    p = _humanoid_extra(tmp_path)
    out = tmp_path / "out" / "LIB.usda"
    res = CliRunner().invoke(main, ["library", "build", "--bvh", str(p), "--auto", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert res.stderr.strip() == f"usdinteract: warning: {p}:205: Frames: 121 but 122 frame lines; reading all 122"
    assert out.is_file()
    # two frames short stays the error it was, with no output
    lines = p.read_text().rstrip("\n").split("\n")
    short = tmp_path / "short.bvh"
    short.write_text("\n".join(lines[:-3]) + "\n")
    res = CliRunner().invoke(main, ["library", "build", "--bvh", str(short), "--auto", "-o",
                                    str(tmp_path / "out2" / "LIB.usda")])
    assert res.exit_code == 1 and "Traceback" not in res.output
    assert res.stderr.strip() == (f"usdinteract: error: {short}:203: truncated MOTION: Frames: 121 but only "
                                  "119 frame lines")
