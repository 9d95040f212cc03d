"""Real-mocap fight crowds (issue 11): interaction share, foot skating and invariants of Bandai scenes.

Run: ``.venv/bin/python benchmarks/bench_bandai.py`` (reads ../shared/mocap/bandai-namco-research-motiondataset-1
or ``USDINTERACT_BANDAI``; skipped with a message without it). ``--quick`` (or ``USDINTERACT_BENCH_QUICK=1``
under ``benchmarks/run.py``): 2 seeds x 15 s. ``--before REV`` also measures the code at git revision REV,
checked out in a ``git worktree`` under the system temp folder and run in a subprocess with that tree first
on ``sys.path`` (this file's measuring code, that tree's package).

What ``make demo-bandai`` does, per library: ``library build --annotations examples/bandai/annotations.toml``
(with graph completion, and with ``--no-complete``), ``patches build --patterns examples/bandai/fight.toml``,
``connect``; then per seed a 20-character x 30 s scene in an 8 x 8 m arena, written in the reused form.
Reported per library and seed, then averaged:

- interaction share (``Scene.interaction_share``) and events;
- synthesised units played and their share of scene time;
- foot skating (``actions.skating``: a foot within 5 cm of the ground sliding faster than 0.25 m/s, as a
  share of contact frames) of the written stage read back through UsdSkel (``usd.scene_quality``), its ratio
  to the library's own source clips, and in memory with planted feet off (``plan_playback(plant_feet=False)``:
  the junction blends alone) and of the units played as placed without blends (``unblended``);
- the write's seconds and bytes with planted feet on and off (reused form);
- invariants: torso penetrations between characters (the composer's torso capsules, 0 wanted), the fastest
  joint speed over the source library's fastest for that joint, and the largest joint rotation step at unit
  changes over the source's largest step for that joint (<= 1 wanted for both; root joints, which carry the
  ground placement, apart: a placement change moves the ground root faster than any source clip does).

Measured on the 2-core shared machine while 3 other sessions ran (timings noisy; 26 min wall, 4.8 min CPU
for both versions), ``--before afa154d`` (graph completion, no planted feet), 3 seeds:

- before: completed library interaction 89.3 %, skating 10.9 % = 2.94 times the library's 3.7 %; without
  completion interaction 7.2 % (characters who struck once cannot approach anyone again), skating 0.10 times
  (they mostly stand); reused form 0.62 MB; 0 penetrations.
- after: completed 89.3 % interaction (88.2-90.2 %), 5-6 synthesised units played for 54.8 % of scene time;
  skating 3.1-3.2 % = 0.85 times the library (2.94 with planted feet off, 4.4 % for the units played
  unblended); reused form 6.64 MB with planted feet against 0.62 MB without (the baked form is ~7 MB: most
  frames near a blend keep a foot corrected until it lifts), write 3.4 s against 0.6 s; 0 penetrations;
  joints at most 0.61 times the source's fastest speed, rotation steps at unit changes at most 0.32 times the
  source's largest (the ground-level root, which carries the placement, moves up to 1.6 times the source's
  fastest root during placement blends, with or without planted feet).
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from worktree import git_worktree  # noqa: E402 - beside this file

CHARACTERS = 20
SECONDS = 30.0
ARENA = (8.0, 8.0)
SEEDS = range(3)
QUICK_SECONDS = 15.0
QUICK_SEEDS = range(2)
ANNOTATIONS = ROOT / "examples" / "bandai" / "annotations.toml"
PATTERNS = ROOT / "examples" / "bandai" / "fight.toml"


def bandai_dir() -> Path:
    return Path(os.environ.get("USDINTERACT_BANDAI", ROOT.parent / "shared" / "mocap" /
                               "bandai-namco-research-motiondataset-1"))


def _skating(positions: list[np.ndarray], fps: float, feet: list[list[int]]) -> tuple[int, int]:
    from usdinteract.actions.skating import skating_counts

    s = c = 0
    for p in positions:
        a, b = skating_counts(p, fps, feet)
        s, c = s + a, c + b
    return s, c


def _feet(skeleton) -> list[list[int]]:
    from usdinteract.actions.skating import foot_joints

    return foot_joints(skeleton)


def _played(scene, library, **kw) -> tuple[list, list]:
    """(world positions, local rotations) per character as plan_playback plays them."""
    from usdinteract.compose.playback import bake_character, plan_playback
    from usdinteract.motion.fk import forward_kinematics

    plan = plan_playback(scene, library, **kw)
    pos, rots = [], []
    for c in plan.characters:
        tl = plan.timelines[c.timeline]
        rot, tr = bake_character(c, tl, plan.frames)
        pos.append(forward_kinematics(tl.skeleton, rot, tr)[1])
        rots.append(rot)
    return pos, rots


def _unblended(scene, library) -> list[np.ndarray]:
    from usdinteract.compose.playback import bake_character, plan_playback
    from usdinteract.motion.fk import forward_kinematics

    try:
        plan = plan_playback(scene, library)
        out = []
        for c in plan.characters:
            tl = plan.timelines[c.timeline]
            rot, tr = bake_character(c, tl, plan.frames, unblended=True)
            out.append(forward_kinematics(tl.skeleton, rot, tr)[1])
        return out
    except TypeError:  # a version without unblended baking
        return []


def _rotation_steps(rot: np.ndarray) -> np.ndarray:
    """Angle (F-1, J) between consecutive frames' local rotations."""
    d = np.abs(np.sum(rot[1:] * rot[:-1], axis=-1))
    return 2.0 * np.arccos(np.clip(d, -1.0, 1.0))


def _source_limits(library) -> tuple[np.ndarray, np.ndarray]:
    """Per joint, the fastest world speed (m/s) and the largest local rotation step (rad) of the source clips."""
    speed, step = [], []
    for clip in library.clips.values():
        if clip.source == "synthesized" or clip.num_frames < 2:
            continue
        speed.append(np.linalg.norm(np.diff(clip.positions, axis=0), axis=-1).max(axis=0) * clip.fps)
        q = clip.rotations / np.linalg.norm(clip.rotations, axis=-1, keepdims=True)
        step.append(_rotation_steps(q).max(axis=0))
    return np.max(speed, axis=0), np.max(step, axis=0)


def _invariants(scene, library, positions: list, rotations: list) -> dict:
    speed_max, step_max = _source_limits(library)
    posed = np.asarray(next(iter(library.clips.values())).skeleton.parents) >= 0
    worst_speed = worst_step = worst_root = 0.0
    for ch, p, r in zip(scene.characters, positions, rotations, strict=True):
        lo = max(ch.enter, 0)
        hi = scene.frames if ch.exit is None else ch.exit + 1
        if hi - lo < 2:
            continue
        v = np.linalg.norm(np.diff(p[lo:hi], axis=0), axis=-1) * library.fps / np.maximum(speed_max, 1e-6)
        worst_speed = max(worst_speed, float(v[:, posed].max()))
        worst_root = max(worst_root, float(v[:, ~posed].max()))
        q = r / np.linalg.norm(r, axis=-1, keepdims=True)
        steps = _rotation_steps(q)
        changes = sorted({int(s.start) for s in ch.segments if lo < s.start < hi})
        if changes:
            # root joints carry the ground placement (a new unit's heading), not a pose: left out
            at = steps[np.array(changes) - 1][:, posed]
            worst_step = max(worst_step, float((at / np.maximum(step_max[posed], 1e-6)).max()))
    return {"speed_over_source": round(worst_speed, 3), "root_speed_over_source": round(worst_root, 3),
            "rotation_step_over_source": round(worst_step, 3)}


def _synth(scene, library) -> tuple[int, float]:
    used, syn, tot = set(), 0, 0
    for c in scene.characters:
        segs = sorted(c.segments, key=lambda s: s.start)
        for k, s in enumerate(segs):
            end = segs[k + 1].start if k + 1 < len(segs) else scene.frames
            n = max(0, min(end, scene.frames) - max(s.start, 0))
            tot += n
            if s.unit in library.synthesized:
                syn += n
                used.add(s.unit)
    return len(used), syn / max(tot, 1)


def _write(scene, library, path: Path, lib_path: Path, plant_feet: bool | None) -> tuple[float, int]:
    """Seconds and bytes of the reused form, planted feet on (None, True) or off (False)."""
    import inspect

    import usdinteract.usd.scene_io as sio

    original = sio.plan_playback
    kw = {}
    if plant_feet is False:
        if "plant_feet" in inspect.signature(sio.write_scene).parameters:
            kw["plant_feet"] = False
        else:   # an older revision (--before) without the switch plans through scene_io's plan_playback
            sio.plan_playback = functools.partial(original, plant_feet=False)
    try:
        t0 = time.perf_counter()
        rep = sio.write_scene(scene, library, path, library_path=lib_path, **kw)
        return time.perf_counter() - t0, rep.bytes_written
    finally:
        sio.plan_playback = original


def _stage_skating(root: Path, library) -> tuple[tuple[int, int], tuple[int, int]]:
    """(scene, library) (skating, contact) counts read back from the written stage."""
    try:
        from pxr import Usd

        from usdinteract.usd.scene_quality import scene_skating
    except ImportError:  # an older version: the characters through read_scene_characters, all frames
        from usdinteract.actions.skating import library_skating
        from usdinteract.usd.scene_io import read_scene_characters

        sk = next(iter(library.clips.values())).skeleton
        s, c = _skating(list(read_scene_characters(root).values()), library.fps, _feet(sk))
        share = library_skating(library)
        return (s, c), (int(round(share * 1e6)), 1000000)
    m = scene_skating(Usd.Stage.Open(str(root)))
    return m.scene, m.library


def _library(workdir: Path, complete: bool) -> Path:
    from usdinteract import api

    lib_path = workdir / ("LIB.usda" if complete else "LIB_nocomplete.usda")
    kw = {} if complete else {"complete": False}
    api.build_library(lib_path, annotations=ANNOTATIONS, progress=False, **kw)
    api.build_patches(lib_path, PATTERNS, workers=1, progress=False)
    api.connect(lib_path, progress=False)
    return lib_path


def measure(seeds, seconds: float, workdir: Path) -> list[dict]:
    """This code's numbers for the completed and the uncompleted library, every seed."""
    from bench_crowd import scene_metrics

    from usdinteract.compose.composer import Composer
    from usdinteract.patches.tracks import library_tracks
    from usdinteract.usd.connectivity_io import read_connectivity
    from usdinteract.usd.library_io import read_library
    from usdinteract.usd.patches_io import read_patches

    rows = []
    for complete in (True, False):
        lib_path = _library(workdir, complete)
        library, patches, table = read_library(lib_path), read_patches(lib_path), read_connectivity(lib_path)
        tracks = library_tracks(library)
        feet = _feet(next(iter(library.clips.values())).skeleton)
        for seed in seeds:
            t0 = time.perf_counter()
            scene = Composer(library, patches, table, characters=CHARACTERS, seconds=seconds, seed=seed,
                             arena=ARENA, tracks=tracks).run(progress=False)
            compose_s = time.perf_counter() - t0
            pos_on, rot_on = _played(scene, library)
            try:
                pos_off, _ = _played(scene, library, plant_feet=False)
            except TypeError:  # a version without planted feet: what it plays is the blends alone
                pos_off = pos_on
            unblended = _unblended(scene, library)
            root = workdir / f"scene_{int(complete)}_{seed}" / "SCENE.usda"
            write_on = _write(scene, library, root, lib_path, None)
            stage, lib_counts = _stage_skating(root, library)
            try:
                write_off = _write(scene, library, workdir / f"off_{int(complete)}_{seed}" / "SCENE.usda",
                                   lib_path, False)
            except TypeError:
                write_off = write_on
            lib_share = lib_counts[0] / max(lib_counts[1], 1)
            n_syn, syn_share = _synth(scene, library)
            on, off = _skating(pos_on, library.fps, feet), _skating(pos_off, library.fps, feet)
            src = _skating(unblended, library.fps, feet) if unblended else (0, 0)
            crowd = scene_metrics(scene, tracks)
            rows.append({
                "complete": complete, "seed": seed, "share": round(float(scene.interaction_share()), 4),
                "events": len(scene.events), "synthesized_units": len(library.synthesized),
                "synthesized_played": n_syn, "synthesized_time_share": round(syn_share, 4),
                "skating_stage": round(stage[0] / max(stage[1], 1), 4), "skating_library": round(lib_share, 4),
                "skating_ratio": round(stage[0] / max(stage[1], 1) / max(lib_share, 1e-9), 3),
                "skating_ik_on": round(on[0] / max(on[1], 1), 4), "skating_ik_off": round(off[0] / max(off[1], 1), 4),
                "skating_ratio_ik_off": round(off[0] / max(off[1], 1) / max(lib_share, 1e-9), 3),
                "skating_unblended": round(src[0] / max(src[1], 1), 4) if src[1] else None,
                "write_s_ik_on": round(write_on[0], 2), "write_s_ik_off": round(write_off[0], 2),
                "bytes_ik_on": write_on[1], "bytes_ik_off": write_off[1],
                "penetrations": crowd["penetrations"], "closest_torsos_m": crowd["closest_torsos_m"],
                **_invariants(scene, library, pos_on, rot_on),
                "speed_over_source_ik_off": _invariants(scene, library, pos_off, rot_on)["speed_over_source"],
                "compose_s": round(compose_s, 2),
            })
            _print_row(rows[-1])
    return rows


KEYS = ("share", "synthesized_time_share", "skating_stage", "skating_library", "skating_ratio", "skating_ik_off",
        "skating_ratio_ik_off", "write_s_ik_on", "write_s_ik_off", "bytes_ik_on", "bytes_ik_off", "penetrations",
        "speed_over_source", "speed_over_source_ik_off", "root_speed_over_source", "rotation_step_over_source",
        "synthesized_played")


MAXED = ("speed_over_source", "speed_over_source_ik_off", "root_speed_over_source", "rotation_step_over_source")  # worst over seeds


def summary(rows: list[dict]) -> dict:
    out = {}
    for complete in (True, False):
        part = [r for r in rows if r["complete"] == complete]
        if part:
            out["completed" if complete else "no_complete"] = {
                k: max(r[k] for r in part) if k in MAXED else round(sum(r[k] for r in part) / len(part), 4)
                for k in KEYS}
    return out


def _print_row(r: dict) -> None:
    print(f"  {'completed' if r['complete'] else 'no-complete'} seed {r['seed']}: interaction {100 * r['share']:.1f} % "
          f"({r['events']} events), synthesised {r['synthesized_played']} units {100 * r['synthesized_time_share']:.1f} "
          f"% of time; skating {100 * r['skating_stage']:.1f} % (x{r['skating_ratio']:.2f} the library's "
          f"{100 * r['skating_library']:.1f} %), planted feet off {100 * r['skating_ik_off']:.1f} % "
          f"(x{r['skating_ratio_ik_off']:.2f})"
          + (f", units unblended {100 * r['skating_unblended']:.1f} %" if r["skating_unblended"] is not None else "")
          + f"; write {r['write_s_ik_on']:.1f} s / {r['bytes_ik_on'] / 1e6:.2f} MB (off {r['write_s_ik_off']:.1f} s /"
          f" {r['bytes_ik_off'] / 1e6:.2f} MB); {r['penetrations']} penetrations, speed x{r['speed_over_source']:.2f},"
          f" rotation step x{r['rotation_step_over_source']:.2f} of the source (speed x"
          f"{r['speed_over_source_ik_off']:.2f} with planted feet off; the ground root x"
          f"{r['root_speed_over_source']:.2f})", flush=True)


def _run_tree(tree: Path, seeds, seconds: float) -> list[dict]:
    code = (f"import sys, json; sys.path.insert(0, {str(tree)!r}); sys.path.insert(1, {str(ROOT / 'benchmarks')!r})\n"
            "import bench_bandai as b, pathlib, tempfile\n"
            "d = pathlib.Path(tempfile.mkdtemp(prefix='bench_bandai_'))\n"
            f"print(json.dumps(b.measure({list(seeds)!r}, {seconds!r}, d)))")
    env = dict(os.environ, PYTHONPATH=str(tree), USDINTERACT_BANDAI=str(bandai_dir()))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tree, env=env)
    if out.returncode:
        raise RuntimeError(f"measuring {tree} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    if not bandai_dir().is_dir():
        print(f"no Bandai mocap at {bandai_dir()} (set USDINTERACT_BANDAI): skipped")
        return {"skipped": str(bandai_dir())}
    quick = "--quick" in argv or os.environ.get("USDINTERACT_BENCH_QUICK") == "1"
    seeds, seconds = (QUICK_SEEDS, QUICK_SECONDS) if quick else (SEEDS, SECONDS)
    before = argv[argv.index("--before") + 1] if "--before" in argv else None
    print(f"{CHARACTERS} characters x {seconds:g} s in {ARENA[0]:g} x {ARENA[1]:g} m, seeds {list(seeds)}", flush=True)
    results: dict = {}
    if before is not None:
        with git_worktree(before, "bench_bandai_tree_") as tree:
            rows = _run_tree(tree, seeds, seconds)
        print(f"before ({before}): {json.dumps(summary(rows))}", flush=True)
        results["before"] = {"rev": before, "seeds": rows, "mean": summary(rows)}
    print("after:", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench_bandai_") as d:
        rows = measure(seeds, seconds, Path(d))
    results["after"] = {"seeds": rows, "mean": summary(rows)}
    for name, s in results["after"]["mean"].items():
        print(f"{name}: interaction {100 * s['share']:.1f} %, synthesised {100 * s['synthesized_time_share']:.1f} % of "
              f"time, skating x{s['skating_ratio']:.2f} the library (planted feet off x{s['skating_ratio_ik_off']:.2f}),"
              f" write {s['bytes_ik_on'] / 1e6:.2f} MB vs {s['bytes_ik_off'] / 1e6:.2f} MB off, "
              f"{s['penetrations']:g} penetrations, speed x{s['speed_over_source']:.2f}, rotation step "
              f"x{s['rotation_step_over_source']:.2f}", flush=True)
    return results


if __name__ == "__main__":
    main()
