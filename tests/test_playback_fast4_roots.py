"""planted_runs._turn_roots (the played frames' roots placed, the stored frames' roots put back in their
piece's placement) components first: the same values to the bit as quat.qmul / qrotate on the strided
(F, 4) / (F, 3) root columns, kept here as the reference."""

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
