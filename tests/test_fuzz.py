"""Property-based fuzzing of the three text readers (BVH, patterns, annotations): random bytes and mutations of
the real files (tests/data/bvh, examples/) either read or raise the project's one-line UsdInteractError; never
another exception (a traceback), and a library build from them writes a whole library or nothing."""

from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path

import pytest
from helpers import DATA, ROOT

# hypothesis keeps a cache folder: in the temp folder, not the checkout
os.environ.setdefault("HYPOTHESIS_STORAGE_DIRECTORY", str(Path(tempfile.gettempdir()) / "usdinteract-hypothesis"))
hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from usdinteract.errors import UsdInteractError  # noqa: E402

BVH_FILES = sorted((DATA / "bvh").glob("*.bvh"))
PATTERN_FILES = sorted(ROOT.glob("examples/*/patterns.toml"))
ANNOTATION_FILES = sorted(ROOT.glob("examples/*/annotations.toml"))
FUZZ = settings(max_examples=200, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
LABELS = {"jab", "straight", "hit_head", "hit_body", "avoid", "dodge", "low_kick", "high_kick", "knockdown",
          "idle", "walk", "get_up", "guard"}


@st.composite
def mutated(draw, sources: list[Path]) -> bytes:
    """One of ``sources`` with a few byte- or token-level edits: deletions, insertions, duplications, swaps."""
    data = bytearray(draw(st.sampled_from(sources)).read_bytes())
    tokens = [b"{", b"}", b"[", b"]", b"=", b",", b"\n", b"nan", b"-1", b"1e309", b"\"", b"JOINT", b"MOTION",
              b"Frames:", b"CHANNELS 99", b"[[clip]]", b"[[pattern]]", b"\x00", b"\xff", b"true", b"0"]
    for _ in range(draw(st.integers(1, 6))):
        if not data:
            break
        i = draw(st.integers(0, len(data) - 1))
        op = draw(st.sampled_from(["delete", "insert", "token", "truncate", "dup"]))
        if op == "delete":
            del data[i:i + draw(st.integers(1, 40))]
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif op == "token":
            data[i:i] = draw(st.sampled_from(tokens))
        elif op == "truncate":
            del data[i:]
        else:
            j = draw(st.integers(i, min(len(data), i + 200)))
            data[j:j] = data[i:j]
    return bytes(data)


def _inputs(sources: list[Path]):
    return st.one_of(st.binary(max_size=400), st.text(max_size=400).map(str.encode), mutated(sources))


def _read(reader, data: bytes, suffix: str, folder: Path | None = None):
    """``reader(path)`` on ``data``: its result, or None when it raised a UsdInteractError; anything else fails."""
    fd, name = tempfile.mkstemp(suffix=suffix, dir=folder)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return reader(Path(name))
    except UsdInteractError as err:
        assert "\n" not in str(err), str(err)
        return None
    finally:
        os.unlink(name)


@FUZZ
@given(_inputs(BVH_FILES), st.booleans())
def test_bvh_reader(data, lenient):
    from usdinteract.motion.bvh import read_bvh

    _read(lambda p: read_bvh(p, lenient=lenient), data, ".bvh")


@FUZZ
@given(_inputs(PATTERN_FILES))
def test_patterns_reader(data):
    from usdinteract.patches.patterns import read_patterns

    _read(lambda p: read_patterns(p, LABELS), data, ".toml")


@FUZZ
@given(_inputs(ANNOTATION_FILES))
def test_annotations_reader(data):
    from usdinteract.actions.annotations import read_annotations

    # in examples/bandai so the relative clip paths of mutated copies resolve as the original's do
    _read(read_annotations, data, ".toml", ANNOTATION_FILES[0].parent)


@settings(max_examples=25, deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow,
                                                                                  HealthCheck.function_scoped_fixture])
@given(mutated(BVH_FILES))
def test_library_build_writes_all_or_nothing(tmp_path, data):
    """A library built from a mutated take: a whole library (root, actions, motion) or no file at all."""
    from usdinteract import api

    fd, name = tempfile.mkstemp(suffix=".bvh", dir=tmp_path)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    out = Path(tempfile.mkdtemp(dir=tmp_path)) / "LIB.usda"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            api.build_library(out, bvh=[name], auto=True, progress=False)
    except UsdInteractError:
        assert not out.parent.exists() or not any(out.parent.iterdir())
    else:
        assert {p.name for p in out.parent.iterdir()} == {"LIB.usda", "LIB_actions.usda", "LIB_motion.usdc"}
