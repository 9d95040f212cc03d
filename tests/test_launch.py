"""Launch parameters from FK on the real jabs and kicks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from usdinteract.actions.launch import launch_params
from usdinteract.actions.unit import ActionUnit
from usdinteract.motion.clip import MotionClip

pytest.importorskip("usdinteract.motion.bvh")


@pytest.fixture(scope="module")
def lib(bandai_lib):
    return bandai_lib


def test_jab_reach_and_height(lib) -> None:
    jabs = lib.units_by_label()["jab"]
    for u in jabs:
        lp = u.launch
        assert lp is not None and lp.effector == "l_hand" and lp.key_frame == u.key_frame
        assert 0.4 <= lp.reach <= 0.9
        assert 1.1 <= lp.height <= 1.45  # shoulder/head height (SOURCE.md: hand ~1.30 m)
        assert np.isclose(np.hypot(lp.effector_offset[0], lp.effector_offset[2]), lp.reach)
        assert np.isclose(np.arctan2(lp.effector_offset[0], lp.effector_offset[2]), lp.direction)


def test_kick_launch(lib) -> None:
    for u in lib.units_by_label()["high_kick"]:
        assert u.launch.reach > 0.7 and u.launch.height > 0.9
    # non-attacks without an effector carry no launch parameters
    assert all(u.launch is None for u in lib.units_by_label()["walk"])


def test_key_frame_found_when_missing(lib) -> None:
    c = lib.clips["punch_normal_001"]
    lp = launch_params(c, ActionUnit("x", "jab", c.name, 95, 134, effector="l_hand"))
    assert abs(lp.key_frame - 114) <= 5  # SOURCE.md peak


def test_invariant_to_ground_placement(lib) -> None:
    c = lib.clips["punch_normal_001"]
    ry = Rotation.from_euler("y", -120, degrees=True)
    rot, tr = c.rotations.copy(), c.translations.copy()
    rot[:, 0] = (ry * Rotation.from_quat(rot[:, 0])).as_quat()
    tr[:, 0] = ry.apply(tr[:, 0]) + [-2.0, 0.0, 5.0]
    moved = MotionClip(c.name, c.skeleton, rot, tr, fps=c.fps)
    u = ActionUnit("x", "jab", c.name, 54, 95, effector="l_hand", key_frame=71)
    a, b = launch_params(c, u), launch_params(moved, u)
    assert np.allclose([a.reach, a.direction, a.height], [b.reach, b.direction, b.height], atol=1e-9)
