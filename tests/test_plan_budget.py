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


def test_chain_bound_never_rules_out_a_walk_the_planner_finds(builtin_tracks):
    """``Moves.arrives_within`` (the bound from every chain of up to three units) says yes to every walk the
    planner finds, at that walk's own frames, short walks (one to three units: chains that must arrive
    themselves) and long ones alike, for both the library's strides and longer ones."""
    rng = np.random.default_rng(11)
    base = locomotion_moves(builtin_tracks)["pose_0"]
    checked = short = 0
    for moves in (base, base.strided(1.25)):
        for _ in range(80):
            start = np.array([*rng.uniform(-1.0, 1.0, 2), rng.uniform(-np.pi, np.pi)])
            d, a = rng.uniform(0.05, 2.5), rng.uniform(-np.pi, np.pi)
            target = start + np.array([d * np.sin(a), d * np.cos(a), rng.uniform(-np.pi, np.pi)])
            path = plan_path(start, target, moves, obstacles=rng.uniform(-3.0, 3.0, (4, 2)))
            if not path:
                continue
            frames = float(sum(moves.frames[i] for i in path))
            assert moves.arrives_within(start, target, frames), (start, target, path)
            checked += 1
            short += len(path) <= 3
    assert checked >= 100 and short >= 30, (checked, short)


def test_chain_bound_is_closer_than_the_start_bound(builtin_tracks):
    """Walks the start-only bound lets through to the search but no chain of units makes in time: the chain
    bound rules them out, and the planner indeed finds none of them within the budget."""
    moves = locomotion_moves(builtin_tracks)["pose_0"]
    rng = np.random.default_rng(3)
    ruled_out = 0
    for _ in range(300):
        start = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        d, a = rng.uniform(0.2, 1.5), rng.uniform(-np.pi, np.pi)
        target = np.array([d * np.sin(a), d * np.cos(a), rng.uniform(-np.pi, np.pi)])
        budget = float(rng.uniform(30.0, 120.0))
        turn = abs(float(np.angle(np.exp(1j * (target[2] - start[2])))))
        start_bound = max(max(d - 0.15, 0.0) / moves.fastest, max(turn - np.radians(15.0), 0.0) / moves.fastest_turn)
        if start_bound - 1.0 > budget or moves.arrives_within(start, target, budget):
            continue
        ruled_out += 1
        full = plan_path(start, target, moves)
        assert full is None or sum(moves.frames[i] for i in full) > budget
    assert ruled_out >= 50, ruled_out
