"""The CLI verbs of the motion-library issue, end to end: build, info, check, malformed input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from helpers import BANDAI_ANNOTATIONS, DATA, assert_one_line_error

from usdinteract.cli import main

# tests/data/bvh/cli_malformed: a five-joint file (MOTION on line 36, frames on lines 39 to 41) broken in one way
# each, and the 1-based line its error must name (None: any line).
MALFORMED = {
    "empty": 1,
    "binary": 1,                # NUL and 0xff bytes
    "truncated": 39,            # ends after the first frame line
    "wrong_count": 39,          # the second frame has 17 values instead of 18
    "unknown_channel": 9,       # Qrotation
    "nan": 40,                  # the third frame's Y position
    "unbalanced_braces": None,  # the brace closing Head's End Site dropped
}
CLI_BVH = DATA / "bvh" / "cli_malformed"


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_bvh_one_line_error_and_no_output(tmp_path: Path, case: str) -> None:
    line = MALFORMED[case]
    bvh = CLI_BVH / f"{case}.bvh"
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    res = CliRunner().invoke(main, ["library", "build", "--bvh", str(bvh), "--auto", "-o", str(out_dir / "LIB.usda")])
    err = assert_one_line_error(res, str(bvh))
    if line is not None:
        assert f"{bvh}:{line}:" in err, err
    else:
        assert f"{bvh}:" in err and err.split(f"{bvh}:")[1].split(":")[0].isdigit(), err
    assert list(out_dir.iterdir()) == []


def test_malformed_bvh_real_process_exit(tmp_path: Path) -> None:
    bvh = CLI_BVH / "wrong_count.bvh"
    out = tmp_path / "LIB.usda"
    proc = subprocess.run([sys.executable, "-m", "usdinteract.cli", "library", "build", "--bvh", str(bvh), "--auto",
                           "-o", str(out)], capture_output=True, text=True)
    assert_one_line_error(proc)
    assert proc.stdout == ""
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
        CliRunner(), ["library", "build", "--annotations", str(BANDAI_ANNOTATIONS)],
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
    assert_one_line_error(res, "--annotations")
    res = CliRunner().invoke(main, ["info", str(tmp_path / "missing.usda")])
    assert res.exit_code == 2
