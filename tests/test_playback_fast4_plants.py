"""motion.plants.contact_points with the lower joint's coordinates gathered alone: the same heights and speeds
to the bit as the gather of every joint's positions and steps it replaced, kept here as the reference."""

from __future__ import annotations

import numpy as np
import pytest

from usdinteract.motion.plants import contact_points


def _reference(positions, joints):
    p = positions[:, joints]
    low = np.argmin(p[..., 1], axis=1)
    n = len(p)
    height = p[np.arange(n), low, 1]
    if n < 2:
        return height, np.zeros(n)
    step = (p[1:] - p[:-1])[np.arange(n - 1), low[1:]]
    speed = np.hypot(step[:, 0], step[:, 2])
    return height, np.concatenate([speed[:1], speed])


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_contact_points_is_the_reference_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    for n in (0, 1, 2, 3, 1000, 60_000):
        m = int(rng.integers(2, 9))
        pos = rng.normal(size=(n, m, 3))
        pos[: n // 5, :, 1] = np.round(pos[: n // 5, :, 1], 1)          # ties: the first lowest joint
        pos[n // 5: n // 4] = 0.0
        for dtype in (np.float64, np.float32):
            for joints in ([0, 1], [m - 1, 0], list(range(m)), [1]):
                for arr in (pos.astype(dtype), pos.astype(dtype)[:, ::-1], pos.astype(dtype).transpose(1, 0, 2)
                            .copy().transpose(1, 0, 2)):
                    want, got = _reference(arr, joints), contact_points(arr, joints)
                    for w, g in zip(want, got, strict=True):
                        assert w.dtype == g.dtype and w.tobytes() == g.tobytes()
