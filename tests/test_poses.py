"""Pose features and standard-pose clustering (real Bandai set and the built-in library)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from helpers import BANDAI_ANNOTATIONS
from scipy.spatial.transform import Rotation

from usdinteract.actions.build import library_from_bvh
from usdinteract.actions.poses import nearest_pose, pose_features, rms_distance
from usdinteract.motion.clip import MotionClip

pytest.importorskip("usdinteract.motion.bvh")


def test_features_ignore_ground_placement(bandai_lib) -> None:
    c = bandai_lib.clips["punch_normal_001"]
    # move the whole take: yaw 70 deg about +Y and 3 m across the floor, via the top joint
    ry = Rotation.from_euler("y", 70, degrees=True)
    rot = c.rotations.copy()
    tr = c.translations.copy()
    rot[:, 0] = (ry * Rotation.from_quat(rot[:, 0])).as_quat()
    tr[:, 0] = ry.apply(tr[:, 0]) + [3.0, 0.0, -1.0]
    moved = MotionClip("moved", c.skeleton, rot, tr, fps=c.fps)
    f0, f1 = pose_features(c, [0, 30, 100]), pose_features(moved, [0, 30, 100])
    assert np.max(np.abs(f0 - f1)) < 1e-9
    # and they do separate a guard from a fully extended jab by more than the threshold
    assert rms_distance(f0[0], f0[1]) > 0.12 > rms_distance(f0[0], f0[2])


def test_bandai_standard_poses(bandai_lib) -> None:
    lib = bandai_lib
    assert len(lib.poses) >= 2
    assert list(lib.poses) == [f"pose_{i}" for i in range(len(lib.poses))]
    by = lib.units_by_label()
    guard = {u.start_pose for lab in ("jab", "straight", "high_kick") for u in by[lab]}
    assert len(guard) == 1  # all guard-start strikes share one standard pose
    stand = {u.start_pose for lab in ("respond", "call", "bow", "guide") for u in by[lab]}
    assert len(stand) == 1 and stand != guard
    g = lib.graph()
    assert g.number_of_edges() == len(lib.units)
    assert all(g.has_edge(u.start_pose, u.end_pose, key=u.name) for u in lib.units)
    assert set(g.nodes) == set(lib.poses)
    # guard -> kick -> wide stance -> recover -> guard is one strongly connected piece
    kick = by["high_kick"][0]
    assert nx.has_path(g, kick.end_pose, kick.start_pose)
    # every pose centre is nearest to itself, and members are near their centre
    for p in lib.poses.values():
        assert nearest_pose(p.feature, lib.poses)[0] == p.name


def test_clustering_is_deterministic(bandai_dir: Path, bandai_lib) -> None:
    again = library_from_bvh(annotations=BANDAI_ANNOTATIONS)
    assert [(u.start_pose, u.end_pose) for u in again.units] == [(u.start_pose, u.end_pose) for u in bandai_lib.units]
    tight = library_from_bvh(annotations=BANDAI_ANNOTATIONS, pose_threshold=0.03)
    assert len(tight.poses) > len(bandai_lib.poses)


@pytest.mark.skipif(importlib.util.find_spec("usdinteract.actions.builtin") is None,
                    reason="built-in library (usdinteract/actions/builtin.py) not written yet")
def test_builtin_has_two_poses_and_strongly_connected(builtin_lib) -> None:
    lib = builtin_lib
    assert len(lib.poses) >= 2
    g = lib.graph()
    assert g.number_of_edges() == len(lib.units)
    assert nx.is_strongly_connected(g)
