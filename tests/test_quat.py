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


def test_quaternion_conversions_match_scipy():
    """motion.quat's rotation vectors and back (the playback's junction blends) agree with scipy's Rotation to
    1e-14, small angles (their series) included."""
    from scipy.spatial.transform import Rotation

    from usdinteract.motion.quat import qconj, qmul, quat_of, qyaw, rotvec_of

    rng = np.random.default_rng(0)
    q = Rotation.random(2000, random_state=1).as_quat()
    p = Rotation.random(2000, random_state=2).as_quat()
    p[:1000] = (Rotation.from_rotvec(rng.normal(size=(1000, 3)) * 1e-5) * Rotation.from_quat(q[:1000])).as_quat()
    ref = (Rotation.from_quat(p) * Rotation.from_quat(q).inv()).as_rotvec()
    got = rotvec_of(qmul(p, qconj(q)))
    assert np.abs(got - ref).max() < 1e-14
    f = rng.uniform(0.0, 1.0, (2000, 1))
    np.testing.assert_allclose(qmul(quat_of(f * got), q), (Rotation.from_rotvec(f * ref) * Rotation.from_quat(q)
                                                            ).as_quat(), atol=1e-14)
    a = rng.uniform(-3.0, 3.0, 50)
    np.testing.assert_allclose(qyaw(a), Rotation.from_rotvec(np.outer(a, [0.0, 1.0, 0.0])).as_quat(), atol=1e-15)
