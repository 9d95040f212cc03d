"""The seed's connectability logic, literally: TEMPORAL CONCATENATION and SPATIAL COMBINATION.

Every function here is elementwise over numpy arrays (one element per pair
of patches, or per candidate alignment), so the vectorized builder and the
per-pair reference evaluate the same formulas.

How the seed's predicates are read:

* ``MATCH[A(i), B(j)]`` is continuity in the action graph: A(i)'s end
  standard pose is B(j)'s start standard pose. When two characters carry on
  *together* (the first two temporal disjuncts), the second MATCH also needs
  their relation to carry on: A's end configuration equals B's start
  configuration within tolerances (theta1/theta2 swapped when the mapping
  crosses). In the single-continue disjuncts ``NOT MATCH[A(2), B(2)]`` is the
  negation of that same joint condition: A(2) cannot carry on as B(2) next
  to A(1) = B(1), so A(2) leaves and B(2) is a newcomer.
* ``COLLISION[X, Y]`` is torso-capsule contact on placed trajectories
  (:mod:`usdinteract.connect.build`); the functions here take its negation,
  ``no_collision``.
* ``END ACTION[A(i)] = START ACTION[B(j)]`` holds when the last unit(s) of
  A(i) are B(j)'s first unit(s) with the same relative timing;
  ``SUBSET[B, A]`` when B(j)'s whole unit sequence is a contiguous run of
  A(i)'s with the same timing and B lies within A's time span.
"""

from __future__ import annotations

import numpy as np

from ..ground import wrap_angle

N_TEMPORAL = 6
N_SPATIAL = 5
# Entries with a patch of three or four characters on either side (connect.build): one character carries on
# (temporal: its poses match; spatial: END ACTION = START ACTION), the others do not collide.
GROUP_TEMPORAL_CASE = 6
GROUP_SPATIAL_CASE = 5

# Temporal disjuncts in the seed's order: (A char, B char) that continue, and
# for the single-continue ones the (A char, B char) that must not collide.
TEMPORAL_CONTINUE = ((1, 1), (1, 2), (1, 1), (1, 2), (2, 1), (2, 2))
TEMPORAL_COLLIDE = (None, None, (2, 2), (2, 1), (1, 2), (1, 1))
# character_map per temporal case: for B's characters 1, 2 the character of A (0 newcomer).
TEMPORAL_MAP = ((1, 2), (2, 1), (1, 0), (0, 1), (2, 0), (0, 2))
# Spatial disjuncts 0-3: END ACTION[A(i)] = START ACTION[B(j)]; 4: SUBSET[B, A].
SPATIAL_SHARED = ((1, 1), (2, 1), (1, 2), (2, 2))


def spatial_map(a_char: int, b_char: int) -> tuple[int, int]:
    """character_map of a spatial entry whose shared character is A(a_char) = B(b_char)."""
    return (a_char, 0) if b_char == 1 else (0, a_char)


def spatial_case(a_char: int, b_char: int) -> int:
    """Index of the END ACTION = START ACTION disjunct for a shared A(a_char) = B(b_char)."""
    return SPATIAL_SHARED.index((a_char, b_char))


# Slack on the (inclusive) tolerances. Patches of one path pair sit on one sampling grid, so
# configuration differences of exactly a tolerance (0.15 m = 1.5 grid steps) are common, and
# the float32 the library stores them in lands such ties on either side: without the slack a
# table built from the read-back library differs from the in-memory one by those ties.
TOLERANCE_SLACK = 1e-6


def config_agrees(end_config: np.ndarray, start_config: np.ndarray, crossed: np.ndarray | bool,
                  r_tolerance: float, angle_tolerance: float) -> np.ndarray:
    """A's end (r, theta1, theta2) vs B's start configuration, per row; ``crossed`` swaps B's angles."""
    e = np.asarray(end_config, float)
    s = np.asarray(start_config, float)
    crossed = np.asarray(crossed, bool)
    t1 = np.where(crossed, s[..., 2], s[..., 1])
    t2 = np.where(crossed, s[..., 1], s[..., 2])
    r_tol = r_tolerance + TOLERANCE_SLACK
    a_tol = angle_tolerance + TOLERANCE_SLACK
    return ((np.abs(e[..., 0] - s[..., 0]) <= r_tol)
            & (np.abs(wrap_angle(e[..., 1] - t1)) <= a_tol)
            & (np.abs(wrap_angle(e[..., 2] - t2)) <= a_tol))


def temporal_concatenation(
    match11, match12, match21, match22, straight_ok, crossed_ok,
    nc22, nc21, nc12, nc11,
) -> np.ndarray:
    """(..., 6) which of the seed's six TEMPORAL CONCATENATION disjuncts hold.

    ``matchIJ`` pose continuity A(I) -> B(J); ``straight_ok``/``crossed_ok``
    the configuration agreement for the mappings (1->1, 2->2) and (1->2,
    2->1); ``ncIJ`` NOT COLLISION[A(I), B(J)].
    """
    both_straight = match11 & match22 & straight_ok      # MATCH[A1,B1] AND MATCH[A2,B2]
    both_crossed = match12 & match21 & crossed_ok        # MATCH[A1,B2] AND MATCH[A2,B1]
    return np.stack([
        both_straight,
        both_crossed,
        match11 & ~both_straight & nc22,   # MATCH[A1,B1] AND NOT MATCH[A2,B2] AND NOT COLLISION[A2,B2]
        match12 & ~both_crossed & nc21,    # MATCH[A1,B2] AND NOT MATCH[A2,B1] AND NOT COLLISION[A2,B1]
        match21 & ~both_crossed & nc12,    # MATCH[A2,B1] AND NOT MATCH[A1,B2] AND NOT COLLISION[A1,B2]
        match22 & ~both_straight & nc11,   # MATCH[A2,B2] AND NOT MATCH[A1,B1] AND NOT COLLISION[A1,B1]
    ], axis=-1)


def spatial_combination(end_start11, end_start21, end_start12, end_start22, subset,
                        nc22, nc12, nc21, nc11, nc_subset) -> np.ndarray:
    """(..., 5) which of the seed's SPATIAL COMBINATION disjuncts hold for one candidate alignment.

    ``end_startIJ``: END ACTION[A(I)] = START ACTION[B(J)]; ``subset``:
    SUBSET[B, A]; ``ncIJ`` NOT COLLISION of the characters the alignment does
    not share (A(3-I), B(3-J)); ``nc_subset`` the same for the SUBSET alignment.
    """
    return np.stack([
        end_start11 & nc22,   # END ACTION[A1] = START ACTION[B1] AND NOT COLLISION[A2, B2]
        end_start21 & nc12,   # END ACTION[A2] = START ACTION[B1] AND NOT COLLISION[A1, B2]
        end_start12 & nc21,   # END ACTION[A1] = START ACTION[B2] AND NOT COLLISION[A2, B1]
        end_start22 & nc11,   # END ACTION[A2] = START ACTION[B2] AND NOT COLLISION[A1, B1]
        subset & nc_subset,   # SUBSET[B, A] AND NOT COLLISION[A, B]
    ], axis=-1)


def run_key(units, frames) -> tuple:
    """Hashable key of a run of units with its timing relative to the run's first start."""
    frames = [int(f) for f in frames]
    return tuple(zip(units, [f - frames[0] for f in frames], strict=True))
