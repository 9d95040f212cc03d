"""The locomotion planner's frame budget (plan_path max_frames): it gives up only on walks too long for it."""

from __future__ import annotations

import numpy as np

from usdinteract.compose.locomotion import locomotion_moves, plan_path


def test_budget_changes_no_walk_that_fits(builtin_tracks):
    """With ``max_frames`` the planner returns what it returns without whenever that walk fits the budget, and
    None only for walks that do not fit (or that it finds none of at all); the budgets here make both happen."""
    moves = locomotion_moves(builtin_tracks)["pose_0"]
    rng = np.random.default_rng(7)
    fits = given_up = 0
    for _ in range(60):
        start = np.array([*rng.uniform(-1.0, 1.0, 2), rng.uniform(-np.pi, np.pi)])
        d, a = rng.uniform(0.5, 4.0), rng.uniform(-np.pi, np.pi)
        target = start + np.array([d * np.sin(a), d * np.cos(a), 0.0])
        target[2] = rng.uniform(-np.pi, np.pi)
        obstacles = rng.uniform(-3.0, 3.0, (6, 2))
        full = plan_path(start, target, moves, obstacles=obstacles)
        frames = None if full is None else int(sum(moves.frames[i] for i in full))
        budget = float(rng.uniform(40.0, 260.0))
        got = plan_path(start, target, moves, obstacles=obstacles, max_frames=budget)
        if frames is not None and frames <= budget:
            assert got == full
            fits += 1
        else:
            # too long (or none at all): given up on, or the same too-long walk found before the bound said so
            assert got is None or got == full
            given_up += got is None
    assert fits >= 10 and given_up >= 10, (fits, given_up)
    # a budget below what even the straight line at the fastest unit takes gives up before searching
    assert plan_path(np.zeros(3), np.array([0.0, 4.0, 0.0]), moves, max_frames=4.0 / moves.fastest - 30) is None
