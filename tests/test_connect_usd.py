"""Connectivity layer: round trip, only its layer changes, and the validator catches a corrupted entry."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from helpers import copy_stage
from pxr import Sdf, Vt

from usdinteract.connect.build import build_connectivity
from usdinteract.usd.connectivity_io import CONNECTIVITY, read_connectivity, write_connectivity
from usdinteract.usd.library_io import layer_path
from usdinteract.usd.patches_io import write_patches
from usdinteract.usd.validate import check_stage

FIELDS = ("kind", "source", "target", "case", "character_map", "time_offset", "placement")


KEEP = ("jab_hit_head", "jab_avoid", "straight_dodge", "straight_knockdown", "dodge_counter")


@pytest.fixture(scope="module")
def patched(build_once, builtin_library, builtin_lib, builtin_patches):
    """The built-in library with the patches of five patterns (read-only; each test changes a copy)."""
    patches = [p for p in builtin_patches if p.pattern in KEEP]

    def build(d):
        write_patches(copy_stage(builtin_library, d), builtin_lib, patches)

    return build_once("connect-usd-patched", build) / "LIB.usda", builtin_lib, patches


@pytest.fixture
def stage_dir(patched, stage_copy):
    root, lib, patches = patched
    return stage_copy(root), lib, patches


def _digest(p):
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_round_trip_and_only_connectivity_layer_changes(stage_dir):
    root, lib, patches = stage_dir
    others = [p for p in root.parent.iterdir() if p.name != layer_path(root, "connectivity").name and p != root]
    before = {p.name: _digest(p) for p in others}
    table = build_connectivity(lib, patches, progress=False)
    assert len(table) > 0
    out = write_connectivity(root, table)
    assert out == layer_path(root, "connectivity")
    assert {p.name: _digest(p) for p in others} == before
    back = read_connectivity(root)
    assert back.patches == table.patches
    for f in FIELDS:
        assert np.array_equal(getattr(back, f), getattr(table, f)), f
    assert back.r_tolerance == pytest.approx(table.r_tolerance)
    assert back.angle_tolerance == pytest.approx(table.angle_tolerance, rel=1e-6)
    # rewriting changes nothing else either, and is byte-stable
    first = _digest(out)
    write_connectivity(root, table)
    assert _digest(out) == first
    assert [i for i in check_stage(root) if i.severity == "error"] == []


def test_validator_reports_corrupted_entry(stage_dir, tmp_path):
    root, lib, patches = stage_dir
    table = build_connectivity(lib, patches, progress=False)
    # corrupt two entries in the written layer: an index out of range, a map that fits no case
    write_connectivity(root, table)
    layer = Sdf.Layer.FindOrOpen(str(layer_path(root, "connectivity")))
    spec = layer.GetPrimAtPath(CONNECTIVITY)
    src = np.array(spec.attributes["source"].default)
    bad = int(np.nonzero(table.kind == 0)[0][0])
    src[bad] = len(table.patches) + 5          # out of range
    spec.attributes["source"].default = Vt.IntArray.FromNumpy(src.astype(np.int32))
    case = np.array(spec.attributes["case"].default)
    bad2 = int(np.nonzero(table.kind == 0)[0][1])
    cmap = np.array(spec.attributes["characterMap"].default)
    cmap[bad2] = (0, 0)                         # no continuing character: fits no temporal case
    spec.attributes["characterMap"].default = Vt.Vec2iArray.FromNumpy(cmap.astype(np.int32))
    layer.Save()
    errs = [i for i in check_stage(root) if i.severity == "error"]
    assert {i.validator for i in errs} == {"usdInteractValidators:ConnectivityInvariants"}
    assert all(i.site == CONNECTIVITY for i in errs)
    text = " ".join(i.message for i in errs)
    assert f"entry {bad}:" in text and f"entry {bad2}:" in text
    assert case.size == len(table)
    write_connectivity(root, table)


def test_validator_reports_pose_mismatch(stage_dir):
    root, lib, patches = stage_dir
    # a table whose temporal entry joins a knockdown end (pose_1) to a standing start (pose_0)
    table = build_connectivity(lib, patches, progress=False)
    ends = {p.name: p.actor(2).end_pose for p in patches}
    names = table.patches
    down = [i for i, n in enumerate(names) if ends[n] != patches[0].actor(1).start_pose]
    e = int(np.nonzero((table.kind == 0) & (table.case == 2))[0][0])
    assert down, "straight_knockdown ends with character 2 down"
    table.source[e] = down[0]
    table.character_map[e] = (2, 0)
    table.case[e] = 4     # A(2) continues as B(1): A(2) ends knocked down, B(1) starts standing
    write_connectivity(root, table)
    errs = [i for i in check_stage(root) if i.severity == "error"]
    assert len(errs) == 1 and errs[0].site == CONNECTIVITY
    assert f"entry {e}:" in errs[0].message and "ends in" in errs[0].message
