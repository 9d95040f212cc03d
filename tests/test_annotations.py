"""Annotation files: round trip, every error names file and line, loading real clips."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import BANDAI_ANNOTATIONS

from usdinteract.actions.annotations import (
    Annotations,
    ClipSpec,
    UnitSpec,
    load_annotated_clips,
    read_annotations,
    write_annotations,
)
from usdinteract.errors import AnnotationError


def _line_of(text: str, needle: str, nth: int = 1) -> int:
    count = 0
    for n, line in enumerate(text.splitlines(), start=1):
        if line.strip().startswith(needle):
            count += 1
            if count == nth:
                return n
    raise AssertionError(f"{needle!r} #{nth} not in text")


def test_round_trip(tmp_path: Path) -> None:
    (tmp_path / "mocap").mkdir()
    for n in ("a", "b"):
        (tmp_path / "mocap" / f"{n}.bvh").write_text("HIERARCHY\n")
    ann = Annotations(
        clips=[
            ClipSpec(file=(tmp_path / "mocap" / "a.bvh").resolve(), name="clip_a", length_units="cm", unit_specs=[
                UnitSpec("jab", (3, 40), effector="l_hand", key_frame=20, name="jab_a"),
                UnitSpec("idle", (40, 55)),
            ]),
            ClipSpec(file=(tmp_path / "mocap" / "b.bvh").resolve(), unit_specs=[UnitSpec("walk", (0, 30))]),
        ],
        fps=24.0, length_units="auto", pose_threshold=0.08,
    )
    out = tmp_path / "ann" / "x.toml"
    write_annotations(ann, out)
    assert "../mocap/a.bvh" in out.read_text()  # written relative to the annotation file
    back = read_annotations(out)
    assert back == ann
    assert back.clips[1].clip_name == "b"
    assert back.clips[0].unit_specs[0].line == _line_of(out.read_text(), "[[clip.unit]]", 1)


def _bad(tmp_path: Path, body: str) -> tuple[Path, str]:
    (tmp_path / "m.bvh").write_text("HIERARCHY\n")
    p = tmp_path / "bad.toml"
    p.write_text(body)
    return p, body


HEAD = '[[clip]]\nfile = "m.bvh"\nname = "m"\n'


@pytest.mark.parametrize(
    ("body", "needle", "nth", "words"),
    [
        (HEAD + "\n[[clip.unit]]\nlabel = \"jab\"\nframes = [10, 5]\n", "frames", 1, ["reversed", "'m'", "unit 1 (jab)"]),
        (HEAD + "\n[[clip.unit]]\nlabel = \"idle\"\nframes = [0, 9]\n\n[[clip.unit]]\nlabel = \"jab\"\n"
         "frames = [10, 20]\nkey_frame = 25\n", "key_frame", 1, ["key_frame 25", "unit 2 (jab)"]),
        ('[[clip]]\nname = "m"\nfile = "missing.bvh"\n', "file", 1, ["file not found", "missing.bvh"]),
        (HEAD + "\n[[clip.unit]]\nlabel = \"jab\"\nframe = [1, 2]\n", "frame ", 1, ["unknown key 'frame'"]),
        (HEAD + "\n[[clip.unit]]\nlabel = \"jab\nframes = [1, 2]\n", "label", 1, ["invalid TOML"]),
        (HEAD + "\n[[clip.unit]]\nlabel = \"jab\"\nframes = [1, 2\n", "frames", 1, ["invalid TOML"]),
    ],
)
def test_errors_name_file_and_line(tmp_path: Path, body: str, needle: str, nth: int, words: list[str]) -> None:
    p, text = _bad(tmp_path, body)
    with pytest.raises(AnnotationError) as ei:
        read_annotations(p)
    err = ei.value
    assert err.where == str(p)
    if "invalid TOML" not in words:
        assert err.line == _line_of(text, needle, nth)
    else:
        assert err.line is not None and err.line >= _line_of(text, needle, nth)
    msg = str(err)
    assert msg.startswith(f"{p}:{err.line}: ")
    for w in words:
        assert w in msg
    assert "\n" not in msg


def _real(tmp_path: Path, bandai_dir: Path, units: str) -> Path:
    p = tmp_path / "real.toml"
    p.write_text(f'[[clip]]\nfile = "{bandai_dir}/dataset-1_punch_normal_001.bvh"\nname = "p1"\n' + units)
    return p


def test_out_of_range_and_unknown_effector(tmp_path: Path, bandai_dir: Path) -> None:
    body = '\n[[clip.unit]]\nlabel = "jab"\nframes = [0, 54]\n\n[[clip.unit]]\nlabel = "jab"\nframes = [54, 400]\n'
    p = _real(tmp_path, bandai_dir, body)
    with pytest.raises(AnnotationError) as ei:
        load_annotated_clips(p)
    assert ei.value.line == _line_of(p.read_text(), "[[clip.unit]]", 2)
    assert "beyond the clip's last frame 223" in str(ei.value) and "'p1' unit 2 (jab)" in str(ei.value)
    p = _real(tmp_path, bandai_dir, '\n[[clip.unit]]\nlabel = "jab"\nframes = [0, 54]\neffector = "Fist_L"\n')
    with pytest.raises(AnnotationError) as ei:
        load_annotated_clips(p)
    assert ei.value.line == _line_of(p.read_text(), "[[clip.unit]]", 1)
    assert "unknown effector 'Fist_L'" in str(ei.value)


def test_load_maps_frames_to_library_rate(tmp_path: Path, bandai_dir: Path) -> None:
    p = _real(tmp_path, bandai_dir, '\n[[clip.unit]]\nlabel = "jab"\nframes = [54, 95]\neffector = "Hand_L"\n'
              "key_frame = 71\n")
    clips, units = load_annotated_clips(p)
    assert clips["p1"].num_frames == 224 and (units[0].start, units[0].end, units[0].key_frame) == (54, 95, 71)
    clips, units = load_annotated_clips(p, fps=15.0)
    assert abs(clips["p1"].fps - 15.0) < 1e-9
    assert (units[0].start, units[0].end, units[0].key_frame) == (27, 48, 36)  # round(x / 2)


def test_example_file_loads(bandai_dir: Path) -> None:
    ann = read_annotations(BANDAI_ANNOTATIONS)
    assert len(ann.clips) == 22 and all(c.file.is_file() for c in ann.clips)
    clips, units = load_annotated_clips(BANDAI_ANNOTATIONS)
    jabs = [u for u in units if u.label == "jab"]
    assert [u.key_frame for u in jabs] == [30, 71, 114, 156, 199]
    assert all(u.effector == "l_hand" for u in jabs)
    assert len({u.name for u in units}) == len(units)
