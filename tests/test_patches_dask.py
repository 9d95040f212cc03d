"""The same patterns on a Dask LocalCluster, a local process pool and in process give the same patches."""

from __future__ import annotations

import pytest

from usdinteract.patches import generate_patches

distributed = pytest.importorskip("distributed")
NAMES = ("jab_hit_head", "jab_avoid", "straight_knockdown", "walk_in_jab", "exchange", "double_jab")


def _key(patches):
    return [(p.name, [a.units for a in p.actors], [a.start_times for a in p.actors], p.r, p.theta1, p.theta2,
             p.delay, p.score, p.terms) for p in patches]


def test_dask_matches_pool_and_in_process(builtin_lib, builtin_patterns):
    pats = [p for p in builtin_patterns if p.name in NAMES]
    local = generate_patches(builtin_lib, pats, top_k=2, workers=1, progress=False)
    pool = generate_patches(builtin_lib, pats, top_k=2, workers=2, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  host="127.0.0.1") as cluster:
        dask = generate_patches(builtin_lib, pats, top_k=2, scheduler=cluster.scheduler_address, progress=False)
    assert len(local) == 2 * len(NAMES)
    assert _key(local) == _key(pool) == _key(dask)
