"""The patch search: soft constraints steer, vectorized == per-candidate evaluator, dedupe, determinism."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from helpers import ROOT, skel_joint_roles, skel_world_positions
from pxr import Usd

from usdinteract.patches import search as S
from usdinteract.patches import search_pattern
from usdinteract.usd.patches_io import export_patch, write_patches

_spec = importlib.util.spec_from_file_location("bench_patches", ROOT / "benchmarks" / "bench_patches.py")
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)


@pytest.fixture(scope="module")
def lib(builtin_lib, builtin_tracks, builtin_patterns):
    return builtin_lib, builtin_tracks, {p.name: p for p in builtin_patterns}


def _world(stage, actor):
    names, roles = skel_joint_roles(actor)
    return skel_world_positions(stage, actor, range(int(stage.GetEndTimeCode()) + 1)), names, roles


def test_soft_constraints_steer_jab_to_head(lib, builtin_library, stage_copy, tmp_path):
    library, tracks, pats = lib
    best = search_pattern(pats["jab_hit_head"], tracks, library.fps, top_k=1)[0]
    root = stage_copy(builtin_library)
    write_patches(root, library, [best])
    out = export_patch(root, best.name, tmp_path / "best.usda")
    stage = Usd.Stage.Open(str(out))
    patch = stage.GetDefaultPrim()
    a1, a2 = patch.GetChild("Actor1"), patch.GetChild("Actor2")
    jab = stage.GetPrimAtPath(a1.GetRelationship("units").GetTargets()[0])
    react = stage.GetPrimAtPath(a2.GetRelationship("units").GetTargets()[0])
    assert (jab.GetAttribute("label").Get(), react.GetAttribute("label").Get()) == ("jab", "hit_head")
    key = jab.GetAttribute("keyFrame").Get()
    pa, names_a, _ = _world(stage, a1)
    pb, _, roles_b = _world(stage, a2)
    hand = names_a.index(jab.GetAttribute("effector").Get())
    d = float(np.linalg.norm(pa[key, hand] - pb[key, roles_b["head"]]))
    assert d < 0.10, d
    # ...and not by luck: a meter farther off the same blow misses by a lot
    assert np.linalg.norm(pa[key, hand] - pb[key, roles_b["head"]] - np.array([0, 0, 1.0])) > 0.5
    # the reaction takes the blow within 3 frames of impact
    react_start = react.GetAttribute("startFrame").Get()
    react_key = react.GetAttribute("keyFrame").Get()
    assert abs(react_key - key) <= 3, (react_key, key)
    assert abs(react_start - key) <= 3, (react_start, key)


def test_vectorized_equals_per_candidate_evaluator(lib):
    library, tracks, pats = lib
    rng = np.random.default_rng(7)
    checked = valid = 0
    for name in ("jab_hit_head", "jab_avoid_straight_hit", "walk_in_jab", "exchange", "knockdown_getup"):
        pat = pats[name]
        p1 = S.enumerate_paths(pat.labels_of(1), tracks)[0]
        p2 = S.enumerate_paths(pat.labels_of(2), tracks)[0]
        cand = S.evaluate_pair(pat, p1, p2, library.fps)
        for i in rng.choice(cand.score.size, size=12, replace=False):
            ref = bench.naive_evaluate(pat, p1, p2, library.fps, float(cand.r[i]), float(cand.theta1[i]),
                                       float(cand.theta2[i]), int(cand.delay[i]))
            assert ref["valid"] == bool(cand.valid[i])
            assert ref["lands"] == bool(cand.lands[i])
            assert ref["order_ok"] == bool(cand.order_ok[i])
            assert ref["penetration_free"] == bool(cand.penetration_free[i])
            for k, v in ref["terms"].items():
                assert v == pytest.approx(float(cand.terms[k][i]), abs=1e-9), (name, k)
            assert ref["score"] == pytest.approx(float(cand.score[i]), abs=1e-9)
            checked += 1
            valid += ref["valid"]
    assert checked == 60 and 0 < valid < checked  # both outcomes were exercised


def test_near_duplicates_dropped(lib):
    library, tracks, pats = lib
    pat = pats["jab_hit_head"]
    patches = search_pattern(pat, tracks, library.fps, top_k=5)
    assert len(patches) == 5
    fps = library.fps
    for i, a in enumerate(patches):
        for b in patches[i + 1:]:
            same_units = [x.units for x in a.actors] == [x.units for x in b.actors]
            close = (abs(a.r - b.r) < 0.1 and abs(a.theta1 - b.theta1) < 0.15 and abs(a.theta2 - b.theta2) < 0.15
                     and abs(a.delay - b.delay) * fps < 3)
            assert not (same_units and close), (a.name, b.name)
    # the dedupe had work to do: the best candidate has valid near neighbours scoring above the second patch
    p1 = S.enumerate_paths(pat.labels_of(1), tracks)[0]
    p2 = S.enumerate_paths(pat.labels_of(2), tracks)[0]
    best = patches[0]
    grid = (best.r + np.linspace(-0.03, 0.03, 3), best.theta1 + np.linspace(-0.05, 0.05, 3),
            best.theta2 + np.linspace(-0.05, 0.05, 3), round(best.delay * fps) + np.arange(-1, 2))
    near = S.evaluate_pair(pat, p1, p2, fps, grid)
    assert np.sum(near.valid & (near.score > patches[4].score)) >= 2
    assert patches[0].score >= patches[1].score >= patches[4].score


def test_search_is_deterministic(lib):
    library, tracks, pats = lib
    for name in ("jab_avoid", "double_jab"):
        a = search_pattern(pats[name], tracks, library.fps, top_k=3)
        b = search_pattern(pats[name], tracks, library.fps, top_k=3)
        assert [(p.name, p.r, p.theta1, p.theta2, p.delay, p.score, [x.start_times for x in p.actors]) for p in a] \
            == [(p.name, p.r, p.theta1, p.theta2, p.delay, p.score, [x.start_times for x in p.actors]) for p in b]
