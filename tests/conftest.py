"""Shared fixtures: the built-in pipeline's stages built once per run, the real mocap, temp copies.

The built-in library, its patches, its connectivity table and a small composed
scene are built once per test run, even under pytest-xdist: the first worker
that asks builds them in a folder every worker sees (the documented xdist
pattern: ``tmp_path_factory.getbasetemp().parent`` and a ``filelock``), the
others wait for it and read the result. Their files are made read-only; a test
that changes a stage copies it first (``helpers.copy_stage`` or the
``stage_copy`` fixture).

In-memory objects (``builtin_lib``, ``builtin_patches``, ``builtin_table``) are
exactly the ones written to those stages: ``builtin_lib`` is rebuilt in each
process (it is deterministic and fast), the patches and the table are computed
once and unpickled by every worker.
"""

from __future__ import annotations

import os
import pickle
import shutil
import stat
from collections.abc import Callable
from pathlib import Path

import pytest
from filelock import FileLock
from helpers import (
    BANDAI,
    BANDAI_ANNOTATIONS,
    BUILTIN_PATTERNS_FILE,
    bandai_files,
    copy_stage,
)

import usdinteract  # noqa: F401  (registers the schema before any stage is opened)

SMALL_SCENE = {"characters": 12, "seconds": 4.0, "arena": (10.0, 10.0), "seed": 0}
"""The ``small_scene`` fixture's composer settings."""


def _shared_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The run's temp folder all xdist workers share (this process's own one without xdist)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def _make_read_only(folder: Path) -> None:
    for p in folder.rglob("*"):
        if p.is_file():
            p.chmod(p.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))


@pytest.fixture(scope="session")
def build_once(tmp_path_factory) -> Callable[[str, Callable[[Path], None]], Path]:
    """``build_once(name, build)``: the shared folder ``name``, filled by ``build(folder)`` once per run.

    The first process to get there builds (under a file lock); every other one
    waits and reuses the folder. A build that failed is retried from an empty
    folder. The files are read-only afterwards.
    """
    root = _shared_root(tmp_path_factory)

    def get(name: str, build: Callable[[Path], None]) -> Path:
        folder = root / name
        done = root / f"{name}.done"
        with FileLock(str(root / f"{name}.lock")):
            if not done.exists():
                if folder.exists():
                    shutil.rmtree(folder)
                folder.mkdir(parents=True)
                build(folder)
                _make_read_only(folder)
                done.touch()
        return folder

    return get


def _pickled(build_once, name: str, make: Callable[[], object]):
    """``make()`` computed once per run, unpickled in every process."""
    folder = build_once(name, lambda d: (d / "data.pkl").write_bytes(pickle.dumps(make())))
    return pickle.loads((folder / "data.pkl").read_bytes())


# --- the built-in library: in memory -------------------------------------------------------
@pytest.fixture(scope="session")
def builtin_lib():
    """The built-in fighter's MotionLibrary (``library_from_builtin()``)."""
    from usdinteract.actions.build import library_from_builtin

    return library_from_builtin()


@pytest.fixture(scope="session")
def builtin_tracks(builtin_lib):
    """Every built-in unit's body-point tracks (``library_tracks``)."""
    from usdinteract.patches.tracks import library_tracks

    return library_tracks(builtin_lib)


@pytest.fixture(scope="session")
def builtin_patterns(builtin_lib) -> list:
    """The patterns of ``examples/builtin/patterns.toml``, in file order."""
    from usdinteract.patches import read_patterns

    return read_patterns(BUILTIN_PATTERNS_FILE, set(builtin_lib.labels()))


@pytest.fixture(scope="session")
def builtin_patches(build_once, builtin_lib, builtin_patterns) -> list:
    """Every built-in pattern's patches (``generate_patches`` on ``builtin_lib``), in pattern order."""
    from usdinteract.patches import generate_patches

    # Two workers: the pool gives the same patches as one process (test_patches_pool), in half the time.
    return _pickled(build_once, "builtin-patches",
                    lambda: generate_patches(builtin_lib, builtin_patterns, workers=2, progress=False))


@pytest.fixture(scope="session")
def builtin_table(build_once, builtin_lib, builtin_patches):
    """The connectivity table of ``builtin_patches`` (``build_connectivity``, default tolerances)."""
    from usdinteract.connect import build_connectivity

    return _pickled(build_once, "builtin-table",
                    lambda: build_connectivity(builtin_lib, builtin_patches, progress=False))


# --- the built-in library: stages (read-only) ------------------------------------------------
@pytest.fixture(scope="session")
def builtin_library(build_once, builtin_lib) -> Path:
    """LIB.usda of the built-in library: motion and actions layers only (``write_library``)."""
    from usdinteract.usd.library_io import write_library

    return build_once("builtin-library", lambda d: write_library(builtin_lib, d / "LIB.usda")) / "LIB.usda"


@pytest.fixture(scope="session")
def builtin_patched(build_once, builtin_library, builtin_lib, builtin_patches) -> Path:
    """``builtin_library`` plus the patches layers of ``builtin_patches`` (``write_patches``)."""
    from usdinteract.usd.patches_io import write_patches

    def build(d: Path) -> None:
        write_patches(copy_stage(builtin_library, d), builtin_lib, builtin_patches)

    return build_once("builtin-patched", build) / "LIB.usda"


@pytest.fixture(scope="session")
def builtin_connected(build_once, builtin_patched, builtin_table) -> Path:
    """``builtin_patched`` plus the connectivity layer of ``builtin_table`` (``write_connectivity``)."""
    from usdinteract.usd.connectivity_io import write_connectivity

    def build(d: Path) -> None:
        write_connectivity(copy_stage(builtin_patched, d), builtin_table)

    return build_once("builtin-connected", build) / "LIB.usda"


@pytest.fixture(scope="session")
def small_scene(build_once, builtin_connected, builtin_lib, builtin_patches, builtin_table,
                builtin_tracks) -> Path:
    """SCENE.usda of a 12-character, 4 s scene composed from ``builtin_connected`` (seed 0, 10 x 10 m arena;
    ``SMALL_SCENE``), written in the reused form; the composed Scene is ``small_scene_object``."""
    from usdinteract.compose.composer import compose
    from usdinteract.usd.scene_io import write_scene

    def build(d: Path) -> None:
        scene = compose(builtin_lib, builtin_patches, builtin_table, tracks=builtin_tracks, **SMALL_SCENE)
        write_scene(scene, builtin_lib, d / "SCENE.usda", library_path=builtin_connected)
        (d / "scene.pkl").write_bytes(pickle.dumps(scene))

    return build_once("builtin-small-scene", build) / "SCENE.usda"


@pytest.fixture(scope="session")
def small_scene_object(small_scene):
    """The composed Scene that ``small_scene`` holds."""
    return pickle.loads((small_scene.parent / "scene.pkl").read_bytes())


@pytest.fixture
def stage_copy(tmp_path) -> Callable[[Path], Path]:
    """``stage_copy(root)``: a writable copy of the stage's folder in this test's tmp_path; its root path."""
    return lambda root: copy_stage(root, tmp_path / Path(root).parent.name)


# --- the real mocap ------------------------------------------------------------------------------
@pytest.fixture(scope="session")
def bandai_dir() -> Path:
    if not bandai_files():
        pytest.skip(f"real mocap not found at {BANDAI} (set USDINTERACT_BANDAI)")
    return BANDAI


@pytest.fixture(scope="session")
def bandai_lib(build_once, bandai_dir):
    """The Bandai library of ``examples/bandai/annotations.toml`` (``library_from_bvh``), built once per run."""
    from usdinteract.actions.build import library_from_bvh

    return _pickled(build_once, "bandai-lib", lambda: library_from_bvh(annotations=BANDAI_ANNOTATIONS))
