"""Bad patterns files: one clear line naming the file (and place), via the API and the CLI (in process for every
case, one real process); library untouched."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from helpers import assert_one_line_error

from usdinteract import api
from usdinteract.cli import main
from usdinteract.patches import PatternError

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
def library(builtin_library):
    # read only: every case must fail before anything is written (the snapshots check it)
    return builtin_library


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
    res = CliRunner().invoke(main, ["patches", "build", str(library), "--patterns", str(f), "--workers", "1"])
    line = assert_one_line_error(res, *needles)
    assert line.startswith(f"usdinteract: error: {f}{loc}"), line
    assert _snapshot(library.parent) == before


def test_bad_patterns_file_real_process(library, tmp_path):
    """The same one line and exit status from a real ``python -m usdinteract.cli`` process."""
    text, loc, needles = CASES["unknown_label"]
    f = tmp_path / "unknown_label.toml"
    f.write_text(text)
    before = _snapshot(library.parent)
    res = subprocess.run([sys.executable, "-m", "usdinteract.cli", "patches", "build", str(library),
                          "--patterns", str(f), "--workers", "1"], capture_output=True, text=True, timeout=120)
    line = assert_one_line_error(res, *needles)
    assert line.startswith(f"usdinteract: error: {f}{loc}"), line
    assert _snapshot(library.parent) == before
