"""planted_runs' feet runs: _turn_roots (the played frames' roots placed, the stored frames' roots put back in
their piece's placement) components first, the same values to the bit as quat.qmul / qrotate on the strided
(F, 4) / (F, 3) root columns; _range_pieces (every range's pieces at once), the same pieces as the per-range
loop it replaced. Both references kept here."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from usdinteract.compose import planted_runs as PR
from usdinteract.motion.quat import qmul, qrotate, qyaw


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("back", [False, True])
def test_turn_roots_is_the_quaternion_products(seed, back):
    rng = np.random.default_rng(seed)
    sk = SimpleNamespace(parents=np.array([-1, 0, 1, -1, 3, 0]))     # two roots
    n = int(rng.integers(1, 5000))
    rot = rng.normal(size=(n, 6, 4)) * rng.uniform(0.5, 2.0, (n, 6, 1))
    tr = rng.normal(size=(n, 6, 3)) * 3.0
    rot[: n // 4, 0] = [0.0, -0.0, 0.0, 1.0]                        # signed zeros kept as the products give
    turn, off = qyaw(rng.uniform(-7.0, 7.0, n)), rng.normal(size=(n, 3)) * 10.0
    want = (rot.copy(), tr.copy())
    for r in (0, 3):
        want[0][:, r] = qmul(turn, want[0][:, r])
        if back:
            want[1][:, r] = qrotate(turn, want[1][:, r] - off)
        else:
            want[1][:, r] = qrotate(turn, want[1][:, r]) + off
    got = (rot.copy(), tr.copy())
    PR._turn_roots(sk, got, turn, off, back=back)
    for w, g in zip(want, got, strict=True):
        assert w.tobytes() == g.tobytes()


def _range_pieces_reference(kt, rng, last, yaw_all, off_all, home, base):
    """The per-range loop _range_pieces replaced: each range's run stored after the one before."""
    bounds = np.searchsorted(rng, np.arange(len(last) + 1))
    out, offset = [], base
    for g in range(len(last)):
        lo, hi = bounds[g], bounds[g + 1]
        keep = kt[lo:hi]
        yaw, off = float(yaw_all[home[g]]), off_all[home[g]]
        begin = keep[np.concatenate([[True], np.diff(keep) > 1])]
        stops = np.append(begin[1:] - 1, last[g])
        stored = np.searchsorted(keep, begin)
        counts = np.diff(np.append(stored, len(keep)))
        out.append([(int(f), offset + int(k), int(c), int(e), yaw, off)
                    for f, k, c, e in zip(begin, stored, counts, stops, strict=True)])
        offset += hi - lo
    return out


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_range_pieces_are_the_per_range_loops(seed):
    rng_ = np.random.default_rng(seed)
    ranges = int(rng_.integers(1, 400))
    pieces = int(rng_.integers(1, 50))
    yaw_all, off_all = rng_.uniform(-4.0, 4.0, pieces), rng_.normal(size=(pieces, 3))
    home = rng_.integers(0, pieces, ranges)
    kt, rng, last, frame = [], [], [], 0
    for g in range(ranges):
        first = frame + int(rng_.integers(0, 9))
        n = int(rng_.integers(1, 60))
        # the range's first frame always stored, then frames held (gaps) or stored
        keep = np.concatenate([[first], first + 1 + np.nonzero(rng_.random(n - 1) < rng_.uniform(0.1, 1.0))[0]])
        kt.append(keep), rng.append(np.full(len(keep), g)), last.append(first + n - 1 + int(rng_.integers(0, 3)))
        frame = last[-1] + 1 + int(rng_.integers(0, 5)) if rng_.random() < 0.7 else 0   # next row: frames anew
    kt, rng, last = np.concatenate(kt), np.concatenate(rng), np.array(last)
    base = int(rng_.integers(0, 10_000))
    got, at = PR._range_pieces(kt, rng, last, yaw_all, off_all, home, base)
    want = _range_pieces_reference(kt, rng, last, yaw_all, off_all, home, base)
    assert len(at) == ranges + 1 and at[-1] == len(got)
    for g, ref in enumerate(want):
        mine = got[at[g]:at[g + 1]]
        assert len(mine) == len(ref)
        for p, (f, k, c, e, yaw, off) in zip(mine, ref, strict=True):
            assert (p.start, p.frame, p.count, p.until) == (f, k, c, e)
            assert all(type(x) is int for x in (p.start, p.frame, p.count, p.until)) and type(p.yaw) is float
            assert p.yaw == yaw and p.translation.tobytes() == off.tobytes()
