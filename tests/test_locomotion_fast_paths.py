"""The locomotion planner's fast paths give what their reference computations give, to the bit."""

from __future__ import annotations

import numpy as np
import pytest

from usdinteract.compose.locomotion import Locomotion, travel_estimate
from usdinteract.ground import rotate_xz, wrap_angle


def _chain_reference(loco: Locomotion, names, start3, yaws, stride):
    """Unit by unit, as the planner placed chains before they were placed at once."""
    yaws = yaws or [0.0] * len(names)
    pose = np.array(start3, float)
    roots, torsos = [], []
    for k, (name, trim) in enumerate(zip(names, yaws, strict=True)):
        r, q = loco.unit_local(name)
        pose = np.array([pose[0], pose[1], float(wrap_angle(pose[2] + trim))])
        r, q = r[1 if k else 0:], q[1 if k else 0:]
        if stride != 1.0:
            step = (stride - 1.0) * r[:, :2]
            r = np.concatenate([r[:, :2] + step, r[:, 2:]], axis=1)
            q = q.copy()
            q[..., 0] += step[:, None, 0]
            q[..., 2] += step[:, None, 1]
        x, z = rotate_xz(r[:, 0], r[:, 1], pose[2])
        root = np.stack([x + pose[0], z + pose[1], wrap_angle(r[:, 2] + pose[2])], -1)
        x, z = rotate_xz(q[..., 0], q[..., 2], pose[2])
        torsos.append(np.stack([x + pose[0], q[..., 1], z + pose[1]], -1))
        roots.append(root)
        pose = root[-1]
    return np.concatenate(roots), np.concatenate(torsos).astype(np.float32)


@pytest.fixture(scope="module")
def loco(builtin_tracks):
    return Locomotion(builtin_tracks, 30.0)


def test_chains_placed_at_once_are_placed_unit_by_unit(loco, builtin_tracks):
    rng = np.random.default_rng(5)
    walks = loco.moves["pose_0"].names
    anything = sorted(builtin_tracks)
    for i in range(150):
        k = int(rng.integers(1, 6))
        names = [str(n) for n in rng.choice(walks if i % 2 else anything, k)]
        yaws = [float(v) for v in rng.choice([0.0, 0.17, -0.17], k)] if i % 3 else None
        stride = (1.0, 1.15, 0.87)[i % 3]
        start = np.array([*rng.uniform(-9, 9, 2), rng.uniform(-3.2, 3.2)])
        root, torso, placed = loco.chain_points(names, start, yaws, stride)
        ref_root, ref_torso = _chain_reference(loco, names, start, yaws, stride)
        assert np.array_equal(root, ref_root) and np.array_equal(torso, ref_torso), (names, yaws, stride)
        # each unit placed where the one before it ended, its junction frame shared
        assert [p[1] for p in placed] == list(np.cumsum([0] + [p[3] - 1 for p in placed[:-1]]))
        for p in placed[1:]:
            assert np.array_equal(p[2][:2], root[p[1], :2])


def test_one_walk_bounds_as_the_arrays_give(loco):
    rng = np.random.default_rng(6)
    for i in range(2000):
        s = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-4, 4)])
        g = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-4, 4)])
        if i % 3 == 0:
            g[:2] = s[:2] + rng.uniform(-0.3, 0.3, 2)     # close by: the walk's "already there" and short cases
        if i % 5 == 0:
            g[2] = s[2] + rng.uniform(-0.3, 0.3)
        stride = (1.0, 1.15, 0.9)[i % 3]
        assert loco.walk_lower_bound(s, g, stride=stride) == loco.walk_lower_bound(s[None], g[None], stride=stride)[0]
        assert loco.travel_time(s, g, stride) == loco.travel_time(s[None], g[None], stride)[0]
        assert travel_estimate(s, g, 0.6 * stride) == travel_estimate(s[None], g[None], 0.6 * stride)[0]
