"""``compose --no-plant-feet`` (api.compose / write_scene ``plant_feet=False``): smaller clip files, more skating."""

from __future__ import annotations

from click.testing import CliRunner
from pxr import Usd

from usdinteract.cli import main
from usdinteract.usd.scene_io import scene_layer_path
from usdinteract.usd.scene_quality import scene_skating


def test_unplanted_write_is_smaller_and_skates_more(builtin_connected, tmp_path):
    out = {}
    for flag in ("--plant-feet", "--no-plant-feet"):
        root = tmp_path / flag.strip("-") / "SCENE.usda"
        res = CliRunner().invoke(main, ["compose", str(builtin_connected), "-o", str(root), "--characters", "8",
                                        "--seconds", "4", "--seed", "1", "--workers", "1", flag])
        assert res.exit_code == 0, res.output
        out[flag] = (scene_layer_path(root, "units").stat().st_size, scene_skating(Usd.Stage.Open(str(root))))
    (planted, m_planted), (free, m_free) = out["--plant-feet"], out["--no-plant-feet"]
    print(f"units layer {planted} B planted, {free} B unplanted; skating {m_planted.scene_share:.2%} planted, "
          f"{m_free.scene_share:.2%} unplanted")
    assert free < 0.8 * planted
    assert m_free.scene_share > m_planted.scene_share
    assert m_free.characters == m_planted.characters == 8
