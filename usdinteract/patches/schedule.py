"""When each unit of a candidate starts: the pattern's order, reactions timed to the blows they take.

The PatternList fixes only the order in which actions start. Each character
plays its units in order; a unit starts as soon as the character is free and
the previous pattern entry has started, and a reaction paired with an attack
waits (holding its standard pose) until it meets the blow. Everything is
vectorized over the candidate launch delays.
"""

from __future__ import annotations

import numpy as np


def schedule(
    entries: list[tuple[int, int]],
    frames: dict[int, np.ndarray],
    receive_after: dict[tuple[int, int], tuple[int, int, int, int]],
    first_start: dict[int, np.ndarray],
) -> dict[int, np.ndarray]:
    """Start frame of every unit of both characters, shape (D, units) per character.

    ``entries`` are (char, unit index) in pattern order, ``frames`` each
    character's unit lengths, ``first_start`` each character's first start
    (D,), and ``receive_after[(c, k)] = (attacker, attack unit, attack key,
    receive)`` times reaction (c, k) so that its receive frame meets the key.
    """
    d = len(next(iter(first_start.values())))
    starts = {c: np.zeros((d, len(f)), dtype=np.int64) for c, f in frames.items()}
    free = {c: first_start[c].copy() for c in frames}
    prev = None
    for c, k in entries:
        if k == 0:
            st = first_start[c].copy()
        else:
            st = free[c].copy()
            if prev is not None:
                st = np.maximum(st, prev)
            if (c, k) in receive_after:
                ca, ka, key, recv = receive_after[(c, k)]
                st = np.maximum(st, starts[ca][:, ka] + key - recv)
        starts[c][:, k] = st
        free[c] = st + frames[c][k] - 1
        prev = st
    return starts


def frame_index(starts: np.ndarray, path_starts: np.ndarray, frames: np.ndarray, total: int) -> np.ndarray:
    """Path frame to show at each global frame (..., total), holding poses while waiting.

    ``starts`` (..., m) are global unit starts, ``path_starts`` (m,) the
    units' offsets in the chained path (junction frames shared), ``frames``
    (m,) their lengths.
    """
    t = np.arange(total)
    k = np.sum(t[..., None] >= starts[..., None, :], axis=-1) - 1          # (..., T)
    k = np.clip(k, 0, len(frames) - 1)
    st = np.take_along_axis(starts, k, axis=-1) if starts.ndim > 1 else starts[k]
    return path_starts[k] + np.clip(t - st, 0, frames[k] - 1)
