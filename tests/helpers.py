"""Shared test helpers: data paths and the real mocap location.

Fixtures live in ``conftest.py``; this module holds plain functions the tests import by name.
"""

from __future__ import annotations

import os
from pathlib import Path

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
DATA = TESTS / "data"
BUILTIN_PATTERNS = ROOT / "examples" / "builtin" / "patterns.toml"
BANDAI_ANNOTATIONS = ROOT / "examples" / "bandai" / "annotations.toml"
BANDAI_PATTERNS = ROOT / "examples" / "bandai" / "patterns.toml"
BANDAI = Path(
    os.environ.get(
        "USDINTERACT_BANDAI",
        ROOT.parent / "shared" / "mocap" / "bandai-namco-research-motiondataset-1",
    )
)


def bandai_files() -> list[Path]:
    """The real mocap's BVH files, sorted; empty when the data set is absent."""
    return sorted(BANDAI.glob("*.bvh")) if BANDAI.is_dir() else []
