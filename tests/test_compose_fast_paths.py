"""The composer's shortcuts give what the plain computations give: the grid hash's array query against the
cells it stands for, and a ranking limited to its first N (``rank(top=N)``) against the full one."""

from __future__ import annotations

import numpy as np

from usdinteract.compose.composer import Composer
from usdinteract.compose.spatial import GridHash


def _cells(lo, hi, cell: float) -> set[tuple[int, int]]:
    return {(i, k) for i in range(int(lo[0] // cell), int(hi[0] // cell) + 1)
            for k in range(int(lo[1] // cell), int(hi[1] // cell) + 1)}


def test_grid_query_is_the_characters_sharing_a_cell():
    rng = np.random.default_rng(1)
    grid, boxes = GridHash(3.0, capacity=8), {}
    for _ in range(400):
        c = int(rng.integers(40))
        if rng.random() < 0.15:
            grid.remove(c)
            boxes.pop(c, None)
            continue
        lo = rng.uniform(-10.0, 30.0, 2)
        hi = lo + rng.uniform(0.0, 8.0, 2)
        grid.update(c, lo, hi)
        boxes[c] = _cells(lo, hi, 3.0)
        qlo = rng.uniform(-10.0, 30.0, 2)
        qhi = qlo + rng.uniform(0.0, 10.0, 2)
        want = sorted(ch for ch, cells in boxes.items() if cells & _cells(qlo, qhi, 3.0))
        got = grid.query_array(qlo, qhi)
        assert got.tolist() == want
        assert grid.query(qlo, qhi) == set(want)


def test_rank_top_orders_its_first_candidates_as_the_full_ranking(builtin_lib, builtin_patches, builtin_table,
                                                                 builtin_tracks):
    comp = Composer(builtin_lib, builtin_patches, builtin_table, characters=60, seconds=12.0, seed=2,
                    tracks=builtin_tracks)
    comp.step(6.0)
    search, t, compared = comp.search, comp.now, 0
    for c in range(comp.n):
        if comp.timelines.enter[c] < 0 or comp.timelines.exit[c] >= 0:
            continue
        blocks = search.for_character(c, t)
        if not blocks or not sum(len(k) for k in blocks):
            continue
        for top in (1, 5, comp.settings.max_checks):
            state = search.rng.bit_generator.state
            order, block, scores = search.rank(blocks, c, t)
            search.rng.bit_generator.state = state
            order_top, _block_top, scores_top = search.rank(blocks, c, t, top=top)
            search.rng.bit_generator.state = state
            assert order_top[:top].tolist() == order[:top].tolist()
            assert np.array_equal(scores_top[order_top[:top]], scores[order[:top]])
            compared += len(block) > top
    assert compared > 10
