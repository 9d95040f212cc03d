"""The local process pool: tracks installed once per worker, patterns in balanced chunks, same patches."""

from __future__ import annotations

import pickle

from usdinteract.patches import generate as G
from usdinteract.patches import generate_patches


def test_chunks_cover_every_pattern_once_and_balance(builtin_patterns, builtin_tracks):
    pats, tracks = builtin_patterns, builtin_tracks
    for workers in (1, 2, 3, 8, 64):
        chunks = G.plan_chunks(pats, tracks, workers)
        assert len(chunks) <= max(1, workers * G.CHUNKS_PER_WORKER)
        assert sorted(i for c in chunks for i, _ in c) == list(range(len(pats)))
        assert all(pats[i] is p for c in chunks for i, p in c)
        loads = [sum(G.cost_estimate(p, tracks) for _, p in c) for c in chunks]
        assert loads == sorted(loads, reverse=True)           # the longest chunk is handed out first
        if len(chunks) > 1:
            biggest = max(G.cost_estimate(p, tracks) for p in pats)
            assert max(loads) - min(loads) <= biggest        # greedy: within one pattern of each other


def test_tasks_do_not_carry_the_tracks(builtin_patterns, builtin_tracks):
    chunk = G.plan_chunks(builtin_patterns, builtin_tracks, 2)[0]
    task = pickle.dumps((G.run_chunk, chunk, 30.0, None, None))
    assert len(task) * 10 < len(pickle.dumps(builtin_tracks))


def test_pool_equals_in_process(builtin_lib, builtin_patterns):
    pats = builtin_patterns[:12]
    local = generate_patches(builtin_lib, pats, top_k=1, workers=1, progress=False)
    pool = generate_patches(builtin_lib, pats, top_k=1, workers=2, progress=False)
    assert [p.name for p in pool] == [p.name for p in local] == [f"{p.name}_0" for p in pats]
    for a, b in zip(local, pool, strict=True):
        assert (a.actors, a.r, a.theta1, a.theta2, a.delay, a.score, a.terms) == \
            (b.actors, b.r, b.theta1, b.theta2, b.delay, b.score, b.terms)
