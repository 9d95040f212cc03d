"""The CLI verbs of the motion-library issue, end to end: build, info, check, malformed input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from usdinteract.cli import main

ROOT = Path(__file__).resolve().parents[1]

GOOD_BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 30 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Head
    {
      OFFSET 0 40 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 15 0
      }
    }
  }
  JOINT LeftUpLeg
  {
    OFFSET 10 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT LeftFoot
    {
      OFFSET 0 -85 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 0 10
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 90 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
0 90 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
0 90 2 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
"""


def _lines(text: str) -> list[str]:
    return text.splitlines(keepends=True)


def _malformed() -> dict[str, tuple[bytes, int]]:
    """name -> (file content, the 1-based line the error must name)."""
    lines = _lines(GOOD_BVH)
    motion_at = next(i for i, ln in enumerate(lines) if ln.startswith("MOTION"))
    first_frame = motion_at + 3  # index of the first frame line
    cases: dict[str, tuple[bytes, int]] = {}
    cases["empty"] = (b"", 1)
    cases["binary"] = (b"\x00\x01\x02\xff\xfe garbage \x00" * 20, 1)
    cases["truncated"] = ("".join(lines[: first_frame + 1]).encode(), first_frame + 2)
    wrong = list(lines)
    wrong[first_frame + 1] = "0 90 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0\n"
    cases["wrong_count"] = ("".join(wrong).encode(), first_frame + 2)
    chan = list(lines)
    chan[8] = chan[8].replace("Xrotation", "Qrotation")
    cases["unknown_channel"] = ("".join(chan).encode(), 9)
    nan = list(lines)
    nan[first_frame + 2] = nan[first_frame + 2].replace("0 90 2", "0 nan 2")
    cases["nan"] = ("".join(nan).encode(), first_frame + 3)
    braces = [ln for i, ln in enumerate(lines) if i != 18]  # drop the brace closing Head's End Site
    assert lines[18].strip() == "}"
    cases["unbalanced_braces"] = ("".join(braces).encode(), None)
    return cases


MALFORMED = _malformed()


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_bvh_one_line_error_and_no_output(tmp_path: Path, case: str) -> None:
    content, line = MALFORMED[case]
    bvh = tmp_path / f"{case}.bvh"
    bvh.write_bytes(content)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    res = CliRunner().invoke(main, ["library", "build", "--bvh", str(bvh), "--auto", "-o", str(out_dir / "LIB.usda")])
    assert res.exit_code == 1, res.output
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in res.output
    assert str(bvh) in err
    if line is not None:
        assert f"{bvh}:{line}:" in err, err
    else:
        assert f"{bvh}:" in err and err.split(f"{bvh}:")[1].split(":")[0].isdigit(), err
    assert list(out_dir.iterdir()) == []


def test_malformed_bvh_real_process_exit(tmp_path: Path) -> None:
    bvh = tmp_path / "bad.bvh"
    bvh.write_bytes(MALFORMED["wrong_count"][0])
    out = tmp_path / "LIB.usda"
    proc = subprocess.run([sys.executable, "-m", "usdinteract.cli", "library", "build", "--bvh", str(bvh), "--auto",
                           "-o", str(out)], capture_output=True, text=True)
    assert proc.returncode == 1
    assert proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert not out.exists() and not any(p.name.startswith(".usdinteract-") for p in tmp_path.iterdir())


def _build_and_inspect(runner: CliRunner, args: list[str], lib: Path) -> dict:
    res = runner.invoke(main, [*args, "-o", str(lib)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(main, ["check", str(lib)])
    assert res.exit_code == 0, res.output
    assert "0 errors" in res.output
    res = runner.invoke(main, ["info", str(lib), "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def _assert_graph(data: dict) -> None:
    assert len(data["standard_poses"]) >= 2
    edges = data["graph"]["edges"]
    assert len(edges) == data["units"]
    poses = {p["name"] for p in data["standard_poses"]}
    assert all(e["from"] in poses and e["to"] in poses for e in edges)
    assert sum(data["units_by_label"].values()) == data["units"]


def test_builtin_library_build_check_info(tmp_path: Path) -> None:
    data = _build_and_inspect(CliRunner(), ["library", "build", "--builtin"], tmp_path / "LIB.usda")
    _assert_graph(data)
    assert set(data["units_by_label"]) == {
        "idle", "walk", "step_back", "sidestep", "turn_left", "turn_right", "jab", "straight", "low_kick",
        "high_kick", "avoid", "dodge", "hit_head", "hit_body", "knockdown", "getup"}
    text = CliRunner().invoke(main, ["info", str(tmp_path / "LIB.usda")]).output
    assert "standard poses: 2" in text and "jab" in text


def test_bandai_library_build_check_info(tmp_path: Path, bandai_dir: Path) -> None:
    data = _build_and_inspect(
        CliRunner(), ["library", "build", "--annotations", str(ROOT / "examples/bandai/annotations.toml")],
        tmp_path / "bandai" / "LIB.usda")
    _assert_graph(data)
    assert len(data["clips"]) == 22
    assert data["units_by_label"]["jab"] == 5 and data["units_by_label"]["high_kick"] == 3


def test_auto_proposal_round_trips(tmp_path: Path, bandai_dir: Path) -> None:
    bvh = bandai_dir / "dataset-1_punch_normal_001.bvh"
    proposal = tmp_path / "proposal.toml"
    runner = CliRunner()
    res = runner.invoke(main, ["library", "build", "--bvh", str(bvh), "--auto", "--write-annotations", str(proposal),
                               "-o", str(tmp_path / "a" / "LIB.usda")])
    assert res.exit_code == 0, res.output
    assert proposal.read_text().count("[[clip.unit]]") >= 5
    res = runner.invoke(main, ["library", "build", "--annotations", str(proposal), "-o", str(tmp_path / "b" / "LIB.usda")])
    assert res.exit_code == 0, res.output
    a = json.loads(runner.invoke(main, ["info", str(tmp_path / "a" / "LIB.usda"), "--json"]).stdout)
    b = json.loads(runner.invoke(main, ["info", str(tmp_path / "b" / "LIB.usda"), "--json"]).stdout)
    assert a["units_by_label"] == b["units_by_label"] and a["graph"]["edges"] == b["graph"]["edges"]


def test_bad_arguments_are_one_line(tmp_path: Path) -> None:
    res = CliRunner().invoke(main, ["library", "build", "--bvh", str(tmp_path / "x.bvh"), "-o", str(tmp_path / "L.usda")])
    assert res.exit_code == 1 and "--annotations" in res.stderr
    res = CliRunner().invoke(main, ["info", str(tmp_path / "missing.usda")])
    assert res.exit_code == 2
