"""Bad patterns files: one clear line naming the file (and place), via the API and the CLI; library untouched."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from usdinteract import api
from usdinteract.actions.build import library_from_builtin
from usdinteract.patches import PatternError
from usdinteract.usd.library_io import write_library

CASES = {
    "unknown_label": ('[[pattern]]\nname = "p"\nsequence = [[1, "jab"],\n  [2, "uppercut"]]\n',
                      ":4:", ["'uppercut'", "hit_head", "jab", "walk"]),
    "too_many": ('[[pattern]]\nname = "many"\nsequence = [' + ", ".join(['[1, "jab"]', '[2, "avoid"]'] * 5) + "]\n",
                 ":3:", ["10 entries", "fewer than 10", "'many'"]),
    "one_char": ('[[pattern]]\nname = "solo"\nsequence = [[1, "jab"], [1, "straight"]]\n',
                 ":1:", ["only character 1", "'solo'"]),
    "empty": ("", "", ["no patterns"]),
    "bad_toml": ('[[pattern]]\nname = "p"\nsequence = [[1, "jab"], [2, "avoid"]\n', ":", ["invalid TOML"]),
}


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    d = tmp_path_factory.mktemp("patterns_lib")
    root = d / "LIB.usda"
    write_library(library_from_builtin(), root)
    return root


def _snapshot(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_patterns_file_api(case, library, tmp_path):
    text, loc, needles = CASES[case]
    f = tmp_path / f"{case}.toml"
    f.write_text(text)
    before = _snapshot(library.parent)
    with pytest.raises(PatternError) as info:
        api.build_patches(library, f, workers=1, progress=False)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(str(f) + loc), msg
    for n in needles:
        assert n in msg, (n, msg)
    assert _snapshot(library.parent) == before


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_patterns_file_cli(case, library, tmp_path):
    text, loc, needles = CASES[case]
    f = tmp_path / f"{case}.toml"
    f.write_text(text)
    before = _snapshot(library.parent)
    res = subprocess.run([sys.executable, "-m", "usdinteract.cli", "patches", "build", str(library),
                          "--patterns", str(f), "--workers", "1"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert lines[0].startswith(f"usdinteract: error: {f}{loc}"), lines[0]
    for n in needles:
        assert n in lines[0]
    assert _snapshot(library.parent) == before
