"""planted_runs' fast paths against the plain quaternion products, to the bit."""

from __future__ import annotations

import numpy as np

from usdinteract.compose import planted_runs as PR
from usdinteract.motion.quat import qmul, qrotate, qyaw


def _case(seed: int = 0, frames: int = 40_000, timeline: int = 900, joints: int = 4):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(timeline, joints, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    p = rng.normal(size=(timeline, joints, 3))
    yaws, offs = rng.uniform(-4, 4, frames), rng.normal(size=(frames, 3))
    idx = rng.integers(0, timeline, frames)
    return q, p, yaws, offs, idx


def test_placed_is_the_quaternion_products_and_a_subset_of_rows_places_the_same():
    q, p, yaws, offs, idx = _case()
    turn = qyaw(yaws)
    turn_c, o_c = np.ascontiguousarray(turn.T)[:, None], np.ascontiguousarray(offs.T)[:, None]
    kq, kp = (np.ascontiguousarray(a.transpose(2, 1, 0)) for a in (q, p))
    got_q, got_p = PR._placed(turn_c, o_c, idx, kq, kp)       # more frames than PLACE_CHUNK: several chunks
    assert len(idx) > PR.PLACE_CHUNK
    ref_q = qmul(turn[:, None], q[idx])
    ref_p = qrotate(turn[:, None], p[idx]) + offs[:, None]
    assert np.array_equal(got_q, ref_q) and np.array_equal(got_p, ref_p)
    # some rows, some joints (the feet of the frames that do not play their source frame): the same values
    rows = np.nonzero(np.random.default_rng(1).random(len(idx)) < 0.3)[0]
    at = [0, 2]
    sub_q, sub_p = PR._placed(turn_c, o_c, idx[rows], kq[:, at], kp[:, at], rows)
    assert np.array_equal(sub_q, got_q[rows][:, at]) and np.array_equal(sub_p, got_p[rows][:, at])


def test_placed_rotations_and_positions_of_different_joints():
    q, p, yaws, offs, idx = _case(seed=2, frames=3000)
    turn = qyaw(yaws)
    turn_c, o_c = np.ascontiguousarray(turn.T)[:, None], np.ascontiguousarray(offs.T)[:, None]
    kq, kp = (np.ascontiguousarray(a.transpose(2, 1, 0)) for a in (q, p))
    all_q, all_p = PR._placed(turn_c, o_c, idx, kq, kp)
    feet_q, all_p2 = PR._placed(turn_c, o_c, idx, np.ascontiguousarray(kq[:, [1, 3]]), kp)
    assert feet_q.shape == (3000, 2, 4) and all_p2.shape == (3000, 4, 3)
    assert np.array_equal(feet_q, all_q[:, [1, 3]]) and np.array_equal(all_p2, all_p)
