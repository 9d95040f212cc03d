"""The README's command block runs as written, in order, on the built-in library (with small sizes); ``--bvh``
takes several files, or they come as arguments; annotated clips not found are looked up among the ``--bvh`` files.
"""

from __future__ import annotations

import re
import shlex
import shutil
import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner
from helpers import BANDAI_ANNOTATIONS, DATA, ROOT, bandai_files

from usdinteract.cli import main
from usdinteract.usd.library_io import layer_path

# Option -> the small value the test runs it with (the README shows production sizes).
SMALL = {"--characters": "6", "--seconds": "2", "--size": "96x54"}
TAKES = {"take1.bvh": DATA / "bvh" / "humanoid_cm.bvh", "take2.bvh": DATA / "bvh" / "humanoid_m.bvh"}


def readme_commands() -> list[str]:
    """Every ``usdinteract ...`` line of the README's "## Commands" code block, comments dropped."""
    section = (ROOT / "README.md").read_text().split("\n## Commands\n", 1)[1]
    block = re.search(r"```\n(.*?)```", section, re.S).group(1)
    lines = [ln.split("  #", 1)[0].strip() for ln in block.splitlines()]
    return [ln for ln in lines if ln.startswith("usdinteract ")]


def small(args: list[str]) -> list[str]:
    """``args`` with every size option's value replaced by the small one (the demo gets them appended)."""
    out = list(args)
    for i, a in enumerate(out[:-1]):
        if a in SMALL:
            out[i + 1] = SMALL[a]
    if out[0] == "demo":
        for opt in ("--characters", "--seconds"):
            if opt not in out:
                out += [opt, SMALL[opt]]
    return out


def test_readme_command_block_parses():
    cmds = readme_commands()
    verbs = {shlex.split(c)[1] for c in cmds}
    assert {"library", "patches", "connect", "compose", "info", "check", "preview", "package", "demo"} <= verbs
    assert any("--bvh take1.bvh take2.bvh" in c for c in cmds)
    assert any("--instanceable" in c for c in cmds)


@pytest.mark.parametrize("part", ["pipeline", "demo"])
def test_every_readme_command_runs_as_written(tmp_path, monkeypatch, part):
    # the demo builds its own stages: it runs beside the other commands (another xdist worker)
    cmds = [c for c in readme_commands() if (shlex.split(c)[1] == "demo") == (part == "demo")]
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    for name, src in TAKES.items():
        shutil.copyfile(src, tmp_path / name)
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    ran, skipped = [], []
    for cmd in cmds:
        args = small(shlex.split(cmd)[1:])
        if any("examples/bandai" in a for a in args) and not bandai_files():
            skipped.append(cmd)  # the real mocap is not on this machine
            continue
        res = runner.invoke(main, args)
        assert res.exit_code == 0, f"README command failed: {cmd}\n{res.output[-3000:]}"
        for opt in ("-o", "--output", "--folder", "--write-annotations"):
            if opt in args:
                target = Path(args[args.index(opt) + 1])
                assert target.exists(), f"{cmd}: no {target}"
        ran.append(cmd)
    assert cmds and len(ran) + len(skipped) == len(cmds) and len(ran) >= len(cmds) - 1
    if part == "demo":
        assert Path("demo_out/scene/SCENE.usda").is_file()
    else:  # what the block built holds together
        assert "0 errors" in runner.invoke(main, ["check", "out/scene/SCENE.usda"]).output
        assert Path("out/SCENE.usdz").stat().st_size > 0


def test_several_bvh_files_after_one_option_or_as_arguments(tmp_path):
    for name, src in TAKES.items():
        shutil.copyfile(src, tmp_path / name)
    a, b = str(tmp_path / "take1.bvh"), str(tmp_path / "take2.bvh")
    forms = {"one --bvh": ["--bvh", a, b, "--auto"], "repeated": ["--bvh", a, "--bvh", b, "--auto"],
             "arguments": [a, b, "--auto"], "mixed": ["--auto", a, "--bvh", b]}
    motion = {}
    for name, args in forms.items():
        out = tmp_path / name.replace(" ", "_") / "LIB.usda"
        res = CliRunner().invoke(main, ["library", "build", *args, "-o", str(out)])
        assert res.exit_code == 0, (name, res.output)
        assert "2 clips" in res.output, (name, res.output)
        motion[name] = layer_path(out, "motion").read_bytes()
    assert len(set(motion.values())) == 1, "every form gives the same library"


def test_annotated_clips_not_found_are_matched_by_name_among_the_bvh_files(tmp_path, bandai_dir):
    # the annotation file moved away from the mocap: its relative paths no longer resolve
    ann = tmp_path / "ann" / "annotations.toml"
    ann.parent.mkdir()
    shutil.copyfile(BANDAI_ANNOTATIONS, ann)
    files = [bandai_dir / Path(c["file"]).name for c in tomllib.loads(ann.read_text())["clip"][:2]]
    res = CliRunner().invoke(main, ["library", "build", "--annotations", str(ann), "--bvh", *map(str, files),
                                    "-o", str(tmp_path / "lib" / "LIB.usda")])
    assert res.exit_code == 0, res.output
    assert "2 clips" in res.output
