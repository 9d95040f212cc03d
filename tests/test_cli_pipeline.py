"""The pipeline verbs end to end through the CLI: patches build, connect, compose, info on each stage."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from helpers import assert_one_line_error, copy_stage

from usdinteract import api
from usdinteract.cli import main
from usdinteract.errors import UsdInteractError

PATTERNS = """
[defaults]
top_k = 2

[[pattern]]
name = "jab_hit_head"
sequence = [[1, "jab"], [2, "hit_head"]]

[[pattern]]
name = "low_kick_dodge"
sequence = [[1, "low_kick"], [2, "dodge"]]

[[pattern]]
name = "straight_knockdown"
sequence = [[1, "straight"], [2, "knockdown"], [2, "getup"]]

[[pattern]]
name = "jab_avoid"
sequence = [[1, "jab"], [2, "avoid"]]
"""

def _invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def _run(*args) -> tuple[int, str, str]:
    res = _invoke(*args)
    return res.exit_code, res.stdout, res.stderr


@pytest.fixture(scope="module")
def connected(build_once, builtin_library) -> Path:
    """The built-in library, the patches of PATTERNS by `patches build` and the table by `connect` (read-only)."""
    def build(d: Path) -> None:
        path = copy_stage(builtin_library, d)
        (d / "patterns.toml").write_text(PATTERNS)
        code, out, err = _run("patches", "build", path, "--patterns", d / "patterns.toml", "--workers", "1")
        assert code == 0, err
        code, out, err = _run("connect", path)
        assert code == 0, err
        assert "entries" in out

    return build_once("cli-pipeline", build) / "LIB.usda"


def test_compose_needs_a_connectivity_table(builtin_library: Path, tmp_path: Path) -> None:
    bare = builtin_library   # motion and actions layers only
    out_file = tmp_path / "scene" / "SCENE.usda"
    res = _invoke("compose", bare, "-o", out_file, "--characters", "4", "--seconds", "2")
    assert_one_line_error(res, "patches build", str(bare))
    assert not out_file.exists()


def test_connect_tolerances_change_the_table(connected: Path, stage_copy) -> None:
    lib = stage_copy(connected)
    loose = api.connect(lib, r_tolerance=0.3, angle_tolerance=30.0, progress=False)
    tight = api.connect(lib, r_tolerance=0.05, angle_tolerance=5.0, progress=False)
    assert tight["entries"] < loose["entries"]
    data = json.loads(_run("info", lib, "--json")[1])
    assert data["connectivity"]["entries"] == tight["entries"]      # the last connect replaced the layer
    assert data["patches"]["count"] == 8


def test_compose_and_scene_info(connected: Path, tmp_path: Path) -> None:
    scene = tmp_path / "SCENE.usda"
    code, out, err = _run("compose", connected, "-o", scene, "--characters", "8", "--seconds", "4", "--seed", "2",
                          "--arena", "8,8")
    assert code == 0, err
    assert "events" in out and "MB reused" in out
    data = json.loads(_run("info", scene, "--json")[1])
    assert data["kind"] == "scene"
    assert data["characters"] == 8
    assert data["frames"] == 121
    assert data["events"] > 0
    assert 0.0 < data["interaction_share"] <= 1.0
    text = _run("info", scene)[1]
    assert "character-time inside an interaction" in text
    code, out, _ = _run("check", scene)
    assert code == 0, out


def test_prefer_unknown_action_lists_labels(connected: Path, tmp_path: Path) -> None:
    assert_one_line_error(_invoke("compose", connected, "-o", tmp_path / "S.usda", "--prefer", "uppercut=2"),
                          "uppercut", "high_kick")
    assert not (tmp_path / "S.usda").exists()


def test_prefer_schedule_parses() -> None:
    labels = ["jab", "high_kick"]
    assert api.parse_preferences(["jab=2"], labels) == {"jab": 2.0}
    assert api.parse_preferences(["jab=1", "5:high_kick=3"], labels) == [(0.0, {"jab": 1.0}),
                                                                         (5.0, {"high_kick": 3.0})]
    with pytest.raises(UsdInteractError, match="not a number"):
        api.parse_preferences(["jab=lots"], labels)


def test_compose_output_must_be_usda(connected: Path, tmp_path: Path) -> None:
    assert_one_line_error(_invoke("compose", connected, "-o", tmp_path / "scene.usdc"), ".usda")
    assert list(tmp_path.iterdir()) == []


def test_scene_info_reads_back_what_was_composed(connected: Path, tmp_path: Path) -> None:
    from usdinteract.usd.scene_io import read_scene_timeline

    res = api.compose(connected, tmp_path / "S.usda", characters=10, seconds=5, seed=1, progress=False)
    back = read_scene_timeline(tmp_path / "S.usda")
    assert [(c.name, c.enter) for c in back.characters] == [(c.name, c.enter) for c in res.scene.characters]
    assert back.events == res.scene.events
    assert any(c.enter > 0 for c in back.characters)         # newcomers: entry read from the visibility samples
    assert api.info(tmp_path / "S.usda")["interaction_share"] == res.scene.interaction_share()
