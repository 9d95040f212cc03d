"""The pipeline verbs end to end through the CLI: patches build, connect, compose, info on each stage."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from usdinteract import api
from usdinteract.cli import main
from usdinteract.errors import UsdInteractError

ROOT = Path(__file__).resolve().parents[1]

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

def _run(*args: str) -> tuple[int, str, str]:
    res = CliRunner().invoke(main, [str(a) for a in args])
    return res.exit_code, res.stdout, res.stderr


@pytest.fixture(scope="module")
def lib(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("pipeline")
    path = d / "LIB.usda"
    assert _run("library", "build", "--builtin", "-o", path)[0] == 0
    (d / "patterns.toml").write_text(PATTERNS)
    code, out, err = _run("patches", "build", path, "--patterns", d / "patterns.toml", "--workers", "1")
    assert code == 0, err
    return path


@pytest.fixture(scope="module")
def connected(lib: Path) -> Path:
    code, out, err = _run("connect", lib)
    assert code == 0, err
    assert "entries" in out
    return lib


def test_compose_needs_a_connectivity_table(lib: Path, tmp_path: Path) -> None:
    # a copy of the library without the connectivity layer
    bare = tmp_path / "bare" / "LIB.usda"
    assert _run("library", "build", "--builtin", "-o", bare)[0] == 0
    out_file = tmp_path / "scene" / "SCENE.usda"
    code, _out, err = _run("compose", bare, "-o", out_file, "--characters", "4", "--seconds", "2")
    assert code == 1
    assert "patches build" in err and str(bare) in err and "Traceback" not in err
    assert not out_file.exists()


def test_connect_tolerances_change_the_table(connected: Path) -> None:
    loose = api.connect(connected, r_tolerance=0.3, angle_tolerance=30.0, progress=False)
    tight = api.connect(connected, r_tolerance=0.05, angle_tolerance=5.0, progress=False)
    assert tight["entries"] < loose["entries"]
    data = json.loads(_run("info", connected, "--json")[1])
    assert data["connectivity"]["entries"] == tight["entries"]      # the last connect replaced the layer
    assert data["patches"]["count"] == 8
    api.connect(connected, progress=False)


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
    code, _out, err = _run("compose", connected, "-o", tmp_path / "S.usda", "--prefer", "uppercut=2")
    assert code == 1
    assert "uppercut" in err and "high_kick" in err and "Traceback" not in err
    assert not (tmp_path / "S.usda").exists()


def test_prefer_schedule_parses() -> None:
    labels = ["jab", "high_kick"]
    assert api.parse_preferences(["jab=2"], labels) == {"jab": 2.0}
    assert api.parse_preferences(["jab=1", "5:high_kick=3"], labels) == [(0.0, {"jab": 1.0}),
                                                                         (5.0, {"high_kick": 3.0})]
    with pytest.raises(UsdInteractError, match="not a number"):
        api.parse_preferences(["jab=lots"], labels)


def test_compose_output_must_be_usda(connected: Path, tmp_path: Path) -> None:
    code, _out, err = _run("compose", connected, "-o", tmp_path / "scene.usdc")
    assert code == 1 and ".usda" in err
    assert list(tmp_path.iterdir()) == []


def test_scene_info_reads_back_what_was_composed(connected: Path, tmp_path: Path) -> None:
    from usdinteract.usd.scene_io import read_scene_timeline

    res = api.compose(connected, tmp_path / "S.usda", characters=10, seconds=5, seed=1, progress=False)
    back = read_scene_timeline(tmp_path / "S.usda")
    assert [(c.name, c.enter) for c in back.characters] == [(c.name, c.enter) for c in res.scene.characters]
    assert back.events == res.scene.events
    assert any(c.enter > 0 for c in back.characters)         # newcomers: entry read from the visibility samples
    assert api.info(tmp_path / "S.usda")["interaction_share"] == res.scene.interaction_share()
