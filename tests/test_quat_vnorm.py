"""quat.vnorm: np.linalg.norm over a short last axis, to the bit, for the layouts the planner passes."""

from __future__ import annotations

import numpy as np
import pytest

from usdinteract.motion.quat import vnorm


@pytest.mark.parametrize("k", [2, 3, 4])
def test_vnorm_is_numpys_norm_bit_for_bit(k):
    rng = np.random.default_rng(k)
    scale = rng.uniform(1e-4, 1e3, size=(300_000, 1))
    flat = rng.normal(size=(300_000, k)) * scale
    cube = rng.normal(size=(4000, 21, k)) * rng.uniform(1e-3, 10, size=(4000, 21, 1))
    for v in (flat, cube, cube[:, 7], cube[::3, 2:9], flat.astype(np.float32), flat[:1][0]):
        got, ref = vnorm(v), np.linalg.norm(v, axis=-1)
        assert np.shape(got) == np.shape(ref) and np.asarray(got).dtype == np.asarray(ref).dtype
        assert np.array_equal(got, ref)
