"""Graph completion (actions.complete): synthesised transitions and in-place locomotion, flagged in USD;
library diagnosis (actions.diagnose) in info and check."""

from __future__ import annotations

import copy

import networkx as nx
import numpy as np
import pytest
from click.testing import CliRunner
from helpers import BANDAI_ANNOTATIONS, assert_valid_stage
from scipy.spatial.transform import Rotation

from usdinteract import api
from usdinteract.actions.build import build_library
from usdinteract.actions.complete import (
    SYNTH_PREFIX,
    CompletionWarning,
    complete_library,
    joint_speeds,
    source_speed_range,
)
from usdinteract.actions.diagnose import library_findings
from usdinteract.actions.legs import leg_chain
from usdinteract.actions.poses import pose_joints
from usdinteract.actions.unit import ActionUnit
from usdinteract.cli import main
from usdinteract.motion.clip import MotionClip
from usdinteract.usd import names as N
from usdinteract.usd.library_io import read_library, write_library
from usdinteract.usd.validate import check_stage


def test_builtin_library_gets_nothing(builtin_lib):
    assert builtin_lib.synthesized == {}
    assert not any(u.name.startswith(SYNTH_PREFIX) for u in builtin_lib.units)
    assert library_findings(builtin_lib) == []
    again = copy.deepcopy(builtin_lib)
    assert complete_library(again).added == {}
    assert len(again.units) == len(builtin_lib.units)


def test_builtin_layers_identical_with_and_without(tmp_path):
    a = api.build_library(tmp_path / "a" / "LIB.usda", builtin=True, progress=False)
    b = api.build_library(tmp_path / "b" / "LIB.usda", builtin=True, progress=False, complete=False)
    assert not a.synthesized and not b.synthesized
    for f in ("LIB.usda", "LIB_actions.usda", "LIB_motion.usdc"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


@pytest.fixture(scope="module")
def bandai_raw(bandai_dir):
    from usdinteract.actions.build import library_from_bvh

    return library_from_bvh(annotations=BANDAI_ANNOTATIONS, complete=False)


def test_bandai_completion_connects_and_walks(bandai_raw, bandai_lib):
    raw_sccs = list(nx.strongly_connected_components(bandai_raw.graph()))
    assert len(raw_sccs) == 7 and not bandai_raw.synthesized
    lib = bandai_lib
    assert nx.is_strongly_connected(lib.graph())
    syn = lib.synthesized
    assert syn and all(n.startswith(SYNTH_PREFIX) for n in syn)
    assert len(lib.units) == len(bandai_raw.units) + len(syn)
    # stand <-> boxing guard, stand <-> slash guard and guard <-> slash guard directly
    guard = lib.unit("punch_normal_001_jab_01").start_pose
    slash = lib.unit("slash_normal_001_slash_01").start_pose
    stand = lib.unit("walk_normal_001_walk_01").start_pose
    edges = {(lib.unit(n).start_pose, lib.unit(n).end_pose) for n in syn}
    for a, b in ((stand, guard), (guard, stand), (stand, slash), (slash, stand), (guard, slash), (slash, guard)):
        assert (a, b) in edges
    # fighters in guard can close in, back off, circle and turn
    for pose in (guard, slash):
        labels = {u.label for u in lib.units if u.start_pose == pose == u.end_pose and u.kind == "locomotion"}
        assert {"walk", "step_back", "sidestep", "turn_left", "turn_right"} <= labels
    # every synthesised unit names real source units
    for n, src in syn.items():
        assert src and all(s in {u.name for u in bandai_raw.units} for s in src), n
    print(f"bandai completion: {len(syn)} units, SCCs {len(raw_sccs)} -> 1")


def test_bandai_synthesised_speeds_inside_source(bandai_lib):
    lib = bandai_lib
    skel = next(iter(lib.clips.values())).skeleton
    limit = source_speed_range(lib, skel)
    body = pose_joints(skel)
    ratios = {n: float(np.max(joint_speeds(lib.clips[lib.unit(n).clip])[body] / limit[body]))
              for n in lib.synthesized}
    print("synthesised peak joint speed / source max:", f"{min(ratios.values()):.2f}-{max(ratios.values()):.2f}")
    assert max(ratios.values()) <= 1.0
    assert not [f for f in library_findings(lib) if f.severity == "error"]


def test_bandai_planted_feet_stay(bandai_lib):
    """A foot planted at a synthesised unit's start does not move until its step."""
    lib = bandai_lib
    for n in lib.synthesized:
        clip = lib.clips[lib.unit(n).clip]
        p = clip.positions
        layered = n.endswith("_layered")
        # the left foot steps from 10 % of a blend on (a layered step starts with one)
        k = 1 if layered else max(1, int(0.1 * (clip.num_frames - 1)))
        for side in ("l", "r"):
            foot = leg_chain(clip.skeleton, side)[2]
            floor = p[:, foot, 1].min()
            if p[0, foot, 1] > floor + 0.05:
                continue
            drift = np.linalg.norm(p[:k + 1, foot] - p[0, foot], axis=-1).max()
            assert drift < 0.01, (n, side, drift)


def test_bandai_flags_round_trip(bandai_lib, tmp_path):
    root = write_library(bandai_lib, tmp_path / "LIB.usda")
    back = read_library(root)
    assert back.synthesized == bandai_lib.synthesized
    text = (tmp_path / "LIB_actions.usda").read_text()
    assert text.count(f"bool {N.SYNTHESIZED} = 1") == len(bandai_lib.synthesized)
    assert f"rel {N.SYNTHESIZED_FROM} = </Library/Actions/kick_normal_001_idle_01>" in text
    data = api.info(root)
    assert {s["unit"] for s in data["synthesized"]} == set(bandai_lib.synthesized)
    issues = check_stage(root)
    assert not [i for i in issues if i.severity == "error"], issues
    assert "NoReactions" in {w["code"] for w in data["warnings"]}


def test_cli_no_complete_warns(bandai_dir, tmp_path):
    out = tmp_path / "raw" / "LIB.usda"
    r = CliRunner().invoke(main, ["library", "build", "--no-complete", "--annotations", str(BANDAI_ANNOTATIONS),
                                  "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "synthesised" not in r.output
    data = api.info(out)
    codes = {w["code"] for w in data["warnings"]}
    assert {"DisconnectedGraph", "NoLocomotion", "NoReactions"} <= codes
    assert "synthesized" not in data
    r = CliRunner().invoke(main, ["check", str(out)])
    assert "strongly connected components" in r.output and "no locomotion" in r.output


def test_lying_body_cannot_be_joined(bandai_dir, tmp_path):
    """A standing take and one lying on the floor: a warning naming both poses, a valid library all the same."""
    from usdinteract.motion.bvh import read_bvh

    stand = read_bvh(bandai_dir / "dataset-1_punch_normal_001.bvh", name="stand")
    rot = stand.rotations.copy()
    trans = stand.translations.copy()
    tip = Rotation.from_euler("x", 90, degrees=True)
    rot[:, 0] = (tip * Rotation.from_quat(rot[:, 0])).as_quat()
    trans[:, 0] = tip.apply(trans[:, 0])
    lying = MotionClip("lying", stand.skeleton, rot, trans, fps=stand.fps)
    units = [ActionUnit("stand_idle", "idle", "stand", 0, 20), ActionUnit("lie_idle", "idle", "lying", 0, 20)]
    with pytest.warns(CompletionWarning) as rec:
        lib = build_library({"stand": stand, "lying": lying}, units)
    msg = str(rec[0].message)
    poses = sorted(lib.poses)
    assert len(poses) == 2 and all(p in msg for p in poses)
    assert not lib.synthesized
    root = write_library(lib, tmp_path / "LIB.usda")
    assert_valid_stage(root)
    assert any("strongly connected" in f.message for f in library_findings(read_library(root)))


def test_bandai_guard_steps_are_layered(bandai_lib):
    """In guard, walking forward and back: a real walk's legs under the guard's upper body."""
    from usdinteract.actions.layering import legs, upper_body

    lib = bandai_lib
    guard = lib.unit("punch_normal_001_jab_01").start_pose
    for label, sign in (("walk", 1.0), ("step_back", -1.0)):
        name = f"{SYNTH_PREFIX}{guard}_{label}_layered"
        held, walked = lib.synthesized[name]
        src = lib.unit(walked)
        assert src.label == label and src.start_pose != guard
        clip = lib.clips[lib.unit(name).clip]
        skel = clip.skeleton
        up, low = upper_body(skel), legs(skel)
        assert len(up) and len(low) and not set(up) & set(low)
        mid = clip.num_frames // 2
        hold = lib.clips[lib.unit(held).clip].rotations[lib.unit(held).end]
        assert np.allclose(np.abs(np.sum(clip.rotations[mid, up] * hold[up], axis=-1)), 1.0, atol=1e-6)
        # it goes somewhere: forward for walk, backward for step_back, in the start's heading frame
        rp, h = clip.root_positions(), clip.headings()
        d = rp[-1] - rp[0]
        along = d[0] * np.sin(h[0]) + d[2] * np.cos(h[0])
        assert sign * along > 0.4, (label, along)


def test_skating_counts_sliding_contact():
    from usdinteract.actions.skating import skating_counts

    f = 31
    pos = np.zeros((f, 2, 3))
    pos[:, 0, 0] = np.linspace(0.0, 1.0, f)   # joint 0 slides 1 m in 1 s on the ground: skates
    pos[:, 1, 1] = 0.02                         # joint 1 stands still on the ground
    assert skating_counts(pos, 30.0, [[0]]) == (f - 1, f - 1)
    assert skating_counts(pos, 30.0, [[1]]) == (0, f - 1)
    pos[:, 1, 1] = 0.2                          # lifted: no contact
    assert skating_counts(pos, 30.0, [[1]]) == (0, 0)


def test_bandai_skating(bandai_lib):
    from usdinteract.actions.skating import library_skating

    src, syn = library_skating(bandai_lib), library_skating(bandai_lib, synthesized=True)
    print(f"bandai skating: source clips {src:.1%}, synthesised units {syn:.1%}")
    assert 0.0 < src < 0.2 and syn < 0.2
