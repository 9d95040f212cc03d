"""planted_targets over many rows and both sides at once: each row as it is alone, bit for bit (the planner
solves characters in groups whose size is a memory knob, never a result)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from usdinteract.compose.footplants import planted_targets


def _runs(rng: np.random.Generator, n: int, p: float) -> np.ndarray:
    """(n,) bool in runs: switch with probability p a frame."""
    return (np.cumsum(rng.random(n) < p) % 2).astype(bool)


def _rows(rows: int, n: int, seed: int):
    rng = np.random.default_rng(seed)
    sides = 2
    walk = np.cumsum(rng.normal(0.0, 0.01, (rows, n, sides, 3)), axis=1)
    played_p = walk + rng.normal(0.0, 0.002, walk.shape)
    source_p = walk + rng.normal(0.0, 0.03, (rows, 1, sides, 3))          # the blend's offset
    q = Rotation.random(rows * n * sides, random_state=rng).as_quat().reshape(rows, n, sides, 4)
    q2 = (Rotation.from_quat(q.reshape(-1, 4)) * Rotation.from_rotvec(rng.normal(0, 0.05, (rows * n * sides, 3)))
          ).as_quat().reshape(q.shape)
    planted = np.stack([np.stack([_runs(rng, n, 0.08) for _ in range(sides)], axis=-1) for _ in range(rows)])
    continuous = rng.random((rows, n)) > 0.05
    lifted = ~planted & (rng.random((rows, n, sides)) > 0.3)
    return (played_p, q), (source_p, q2), planted, continuous, lifted


def test_rows_together_are_rows_alone():
    played, source, planted, continuous, lifted = _rows(7, 240, 0)
    together = planted_targets(played, source, planted, continuous, lifted)
    assert together[2].any() and not together[2].all()
    for r in range(len(planted)):
        alone = planted_targets((played[0][r], played[1][r]), (source[0][r], source[1][r]), planted[r],
                                continuous[r], lifted[r])
        for a, b in zip(alone, together, strict=True):
            assert np.array_equal(a, b[r])

