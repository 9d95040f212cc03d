"""Shared fixtures: the real Bandai mocap (skipped when absent) and temp outputs."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

import usdinteract  # noqa: F401  (registers the schema before any stage is opened)

ROOT = Path(__file__).resolve().parents[1]
BANDAI = Path(
    os.environ.get(
        "USDINTERACT_BANDAI",
        ROOT.parent / "shared" / "mocap" / "bandai-namco-research-motiondataset-1",
    )
)


def bandai_files() -> list[Path]:
    return sorted(BANDAI.glob("*.bvh")) if BANDAI.is_dir() else []


@pytest.fixture(scope="session")
def bandai_dir() -> Path:
    if not bandai_files():
        pytest.skip(f"real mocap not found at {BANDAI} (set USDINTERACT_BANDAI)")
    return BANDAI
