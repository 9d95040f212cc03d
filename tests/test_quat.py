"""The numpy quaternion products used by FK agree with scipy's Rotation."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from usdinteract.motion.quat import qmul, qrotate


def test_qmul_and_qrotate_match_scipy() -> None:
    a = Rotation.random(500, random_state=1)
    b = Rotation.random(500, random_state=2)
    v = np.random.default_rng(0).normal(size=(500, 3))
    prod = qmul(a.as_quat(), b.as_quat())
    assert np.allclose(Rotation.from_quat(prod).as_matrix(), (a * b).as_matrix(), atol=1e-12)
    assert np.allclose(qrotate(a.as_quat(), v), a.apply(v), atol=1e-12)
    # broadcasting over extra leading axes
    q = a.as_quat().reshape(5, 100, 4)
    assert np.allclose(qrotate(q, v.reshape(5, 100, 3)).reshape(-1, 3), a.apply(v), atol=1e-12)
