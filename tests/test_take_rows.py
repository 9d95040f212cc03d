"""The planted-feet planner gathers rows with np.take(axis=...) where it indexed with integer arrays: the same
copies to the bit for the arrays it gathers from (float64 rows of 3 or 4 (strided views too), bool flags,
int64 frames, components-first (C, K, L) arrays along frames), negative indices included."""

from __future__ import annotations

import numpy as np


def test_take_is_fancy_indexing():
    rng = np.random.default_rng(5)
    big = rng.normal(size=(500, 7, 4))
    sources = [rng.normal(size=(500, 3)), rng.normal(size=(500, 4)), big[:, 3], big[:, 2, :3], rng.normal(size=500),
               rng.random((500, 2)) > 0.5, rng.integers(0, 99, 500), rng.normal(size=(500, 4)).astype(np.float32)]
    for idx in (rng.integers(-500, 500, 1000), rng.integers(0, 500, (12, 31)), np.zeros(0, dtype=np.int64)):
        for a in sources:
            t, f = np.take(a, idx, axis=0), a[idx]
            assert t.dtype == f.dtype and t.shape == f.shape and t.tobytes() == f.tobytes()
    comp = rng.normal(size=(4, 2, 500))
    fc = rng.integers(0, 500, 333)
    assert np.take(comp, fc, axis=2).tobytes() == comp[:, :, fc].tobytes()
