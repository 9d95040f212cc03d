"""Retargeting onto studio character assets: error per role, skating, strike contacts, compose+write time.

Run: ``.venv/bin/python benchmarks/bench_retarget.py`` (``--quick``, or
``USDINTERACT_BENCH_QUICK=1`` under ``benchmarks/run.py``: 30 characters x
20 s instead of 100 x 60 s).

Two assets built the way the tests build them (``tests/retarget_assets.py``)
from the built-in fighter: ``brute`` (Unreal names, 1.15x, Y up, metres) and
``scout`` (Mixamo names, 0.9x with 1.2x legs, Z up, centimetres), both in a
T-pose with bone-aligned joint frames, twist, finger and root joints. Reported:

- per role, the end effector's error relative to the hips against the source
  scaled by the asset's proportions (arms and torso by its scale, legs by
  scale x legs), over every clip of the library, without and with the IK;
- foot skating (share of ground-contact frames that slide, the metric of
  ``actions.skating``): the library's own clips, retargeted without and with
  the plant IK, and the composed scene before and after retargeting;
- strike contact distance at key frames (the attacker's effector to the
  opponent's nearest torso/head joint) against the source's scaled by the
  opponent's size, before and after the strike IK;
- read back from the written stage (UsdSkel): torso penetrations of the
  retargeted crowd (hips-neck capsules, each of radius ``TORSO_RADIUS`` times
  the character's size, while both are visible) and foot skating against the
  library's own clips (``check``'s SceneSkating);
- strides read from the stage: each whole walk unit's hips travel over the
  library unit's, per the character's stride (its legs over the library's);
- ``api.compose`` wall and CPU time without and with ``character=[brute=3,
  scout=1]`` and a 0.92-1.08 height range, with each asset's units shared by
  value clips (the default) and baked (``reuse=False``), in the same run (the
  machine is shared: compare the ratios), and the layers' bytes.

Measured (100 x 60 s, 2 shared cores, this change): 0 torso overlaps (gap
1.6 cm), skating 0.57x the library's clips, 843 hits 93.6 % within 0.15 m
(before strides: 90.3 % of 729), strides 1.00-1.23 with walks
0.985 (0.974-1.000) of library length x stride; compose + write CPU 2.40x the
plain scene's with clips, 2.57x baked; 85.2 MB of layers with clips against
95.3 MB baked.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
FULL = (100, 60.0)
QUICK = (30, 20.0)
ASSETS = {"brute": ("unreal", 1.15, 1.0, False, 1.0), "scout": ("mixamo", 0.9, 1.2, True, 0.01)}
LEG_ROLES = ("l_knee", "r_knee", "l_foot", "r_foot", "l_toe", "r_toe")
ROLES = ("head", "l_elbow", "r_elbow", "l_hand", "r_hand", *LEG_ROLES)


def _cpu() -> float:
    """CPU seconds of this process and its finished children (tile workers)."""
    import resource

    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + kids.ru_utime + kids.ru_stime


def role_errors(library, source, target, scale: float, legs: float) -> dict:
    """Per role, (mean, max) effector error (m) relative to the hips, without and with the IK."""
    from usdinteract.retarget import Retargeter

    rt = Retargeter(source, target)
    out: dict = {}
    for plant in (False, True):
        errs: dict[str, list[np.ndarray]] = {r: [] for r in ROLES}
        for clip in library.clips.values():
            tp = rt.transfer(clip.rotations, clip.translations, clip.fps, plant=plant).world()[1]
            sp = clip.positions
            hs, ht = sp[:, source.roles["hips"]], tp[:, target.roles["hips"]]
            for r in ROLES:
                k = scale * (legs if r in LEG_ROLES else 1.0)
                errs[r].append(np.linalg.norm((tp[:, target.roles[r]] - ht) - k * (sp[:, source.roles[r]] - hs), axis=-1))
        out["ik" if plant else "no_ik"] = {r: (float(np.concatenate(v).mean()), float(np.concatenate(v).max()))
                                           for r, v in errs.items()}
    return out


def clip_skating(library, source, target) -> dict:
    from usdinteract.actions.skating import foot_joints, library_skating, skating_counts
    from usdinteract.retarget import Retargeter

    rt = Retargeter(source, target)
    res = {"library": library_skating(library)}
    for plant in (False, True):
        s = c = 0
        for clip in library.clips.values():
            tp = rt.transfer(clip.rotations, clip.translations, clip.fps, plant=plant).world()[1]
            a, b = skating_counts(tp, clip.fps, foot_joints(target))
            s, c = s + a, c + b
        res["ik" if plant else "no_ik"] = s / max(c, 1)
    return res


def stage_torsos(path: Path, sizes: dict[str, float] | None = None) -> dict:
    """Torso penetration read from the written stage: pair-frames and the deepest overlap (m), hips-neck capsules
    of radius TORSO_RADIUS x each character's size (``sizes``, else its ``usdinteract:bodySize`` on the stage),
    frames where both are visible."""
    from usdinteract.ground import TORSO_RADIUS, segment_distance
    from usdinteract.usd.retarget_io import stage_role_paths

    paths = stage_role_paths(path, ("hips", "neck"))
    sizes = sizes if sizes is not None else {n: p[2] for n, p in paths.items()}
    names = sorted(n for n in paths if n in sizes)
    worst, pen, pairs = np.inf, 0, 0
    for i, a in enumerate(names):
        pa, va, _ = paths[a]
        for b in names[i + 1:]:
            pb, vb, _ = paths[b]
            both = va & vb
            if not both.any():
                continue
            d = segment_distance(pa[both, 0], pa[both, 1], pb[both, 0], pb[both, 1]) - \
                TORSO_RADIUS * (sizes[a] + sizes[b])
            worst = min(worst, float(d.min()))
            k = int((d < -1e-4).sum())
            pen, pairs = pen + k, pairs + (k > 0)
    return {"characters": len(names), "torso_clearance_min_m": worst, "torso_penetrating_pair_frames": pen,
            "penetrating_pairs": pairs}


def stage_skating(path: Path) -> dict:
    from usdinteract.usd.scene_quality import scene_skating
    from usdinteract.usd.stage import open_stage

    m = scene_skating(open_stage(path))
    return {"scene_share": m.scene_share, "library_share": m.library_share, "ratio": m.ratio} if m else {}


def stage_hits(path: Path) -> dict:
    """Hits that land read from the written stage (usd.strikes: the attacking joint to the struck bones at each
    hit reaction's key frame, joints by role): share within HIT_REACH, median and worst distance."""
    from usdinteract.usd.strikes import landing_share, stage_strikes

    hits = stage_strikes(path)
    d = np.array([h.distance for h in hits])
    return {"hits": len(hits), "landing_share": landing_share(hits),
            "median_m": float(np.median(d)) if d.size else None, "max_m": float(d.max()) if d.size else None}


def stage_strides(path: Path, scene, tracks) -> dict:
    """Strides read from the written stage: each whole walk unit a character plays on its way somewhere, its hips'
    ground travel over the library unit's, against the character's stride (its legs over the library's)."""
    from usdinteract.usd.retarget_io import stage_role_paths

    hips = {n: p[0][:, 0] for n, p in stage_role_paths(path, ("hips",)).items()}
    ratio, legs = [], []
    for ch in scene.characters:
        segs = sorted(ch.segments, key=lambda s: s.start)
        for a, b in zip(segs, segs[1:], strict=False):
            tr = tracks[a.unit]
            whole = a.first == 0 and (a.count is None or a.count == tr.frames)
            if tr.label != "walk" or not whole or a.patch or b.patch or b.start != a.start + tr.frames - 1 \
                    or ch.name not in hips:
                continue
            travel = float(np.hypot(*(hips[ch.name][b.start, [0, 2]] - hips[ch.name][a.start, [0, 2]])))
            ratio.append(travel / float(np.hypot(tr.end[0], tr.end[1])) / ch.stride)
            legs.append(ch.stride)
    r = np.array(ratio)
    return {"walks": len(ratio), "strides": [float(min(legs, default=1)), float(max(legs, default=1))],
            "travel_over_library_per_stride": {"median": float(np.median(r)), "p5": float(np.percentile(r, 5)),
                                               "p95": float(np.percentile(r, 95))} if r.size else None}


def scene_measures(scene_res, sources) -> dict:
    """Skating before/after, strike contacts before/after IK, torso penetrations with sized capsules."""
    from usdinteract.actions.skating import foot_joints, skating_counts
    from usdinteract.ground import TORSO_RADIUS, segment_distance
    from usdinteract.motion.fk import forward_kinematics

    done = scene_res.retargeted
    s0 = c0 = s1 = c1 = 0
    hips, neck, radius = [], [], []
    for c in sources.characters:
        sp = forward_kinematics(c.skeleton, c.rotations, c.translations)[1]
        a, b = skating_counts(sp, sources.fps, foot_joints(c.skeleton))
        s0, c0 = s0 + a, c0 + b
        m = done.motions.get(c.key)
        if m is None:
            continue
        tp = m.world()[1]
        a, b = skating_counts(tp, sources.fps, foot_joints(m.skeleton))
        s1, c1 = s1 + a, c1 + b
        hips.append(tp[:, m.skeleton.roles["hips"]])
        neck.append(tp[:, m.skeleton.roles["neck"]])
        radius.append(TORSO_RADIUS * done.sizes[c.name])
    worst, pen = np.inf, 0
    for i in range(len(hips)):
        for j in range(i + 1, len(hips)):
            d = segment_distance(hips[i], neck[i], hips[j], neck[j]) - (radius[i] + radius[j])
            worst = min(worst, float(d.min()))
            pen += int((d < -1e-4).sum())
    before = np.array([abs(k.before - k.expected) for k in done.contacts])
    after = np.array([abs(k.after - k.expected) for k in done.contacts])
    return {"skating_source": s0 / max(c0, 1), "skating_retargeted": s1 / max(c1, 1),
            "skating_ratio": (s1 / max(c1, 1)) / max(s0 / max(c0, 1), 1e-12),
            "strikes": len(done.contacts),
            "contact_error_before_ik_m": {"median": float(np.median(before)), "mean": float(before.mean()),
                                          "max": float(before.max())} if len(before) else None,
            "contact_error_after_ik_m": {"median": float(np.median(after)), "mean": float(after.mean()),
                                         "max": float(after.max())} if len(after) else None,
            "torso_clearance_min_m": worst, "torso_penetrating_frames": pen}


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    quick = "--quick" in argv or os.environ.get("USDINTERACT_BENCH_QUICK") == "1"
    characters, seconds = QUICK if quick else FULL
    from retarget_assets import studio_skeleton, write_asset

    from usdinteract import api
    from usdinteract.usd.library_io import read_library
    from usdinteract.usd.retarget_io import read_scene_sources

    out: dict = {"characters": characters, "seconds": seconds, "machine": "2 shared cores, loaded"}
    with tempfile.TemporaryDirectory(prefix="bench-retarget-") as d:
        work = Path(d)
        lib_path = work / "lib" / "LIB.usda"
        api.build_library(lib_path, builtin=True)
        api.build_patches(lib_path, ROOT / "examples" / "builtin" / "patterns.toml", workers=1, progress=False)
        api.connect(lib_path, progress=False)
        library = read_library(lib_path)
        source = next(iter(library.clips.values())).skeleton
        specs = []
        for name, (conv, scale, legs, z_up, mpu) in ASSETS.items():
            sk = studio_skeleton(source, conv, scale, legs=legs)
            path = write_asset(work / "assets" / f"{name}.usda", sk, z_up=z_up, meters_per_unit=mpu, root=f"/{name}")
            specs.append(f"{path}={3 if name == 'brute' else 1}")
            out[name] = {"role_error_m": role_errors(library, source, sk, scale, legs),
                         "clip_skating": clip_skating(library, source, sk)}
        t, c = time.perf_counter(), _cpu()
        api.compose(lib_path, work / "plain" / "SCENE.usda", characters=characters, seconds=seconds, seed=0,
                    progress=False)
        plain, plain_cpu = time.perf_counter() - t, _cpu() - c
        t, c = time.perf_counter(), _cpu()
        res = api.compose(lib_path, work / "cast" / "SCENE.usda", characters=characters, seconds=seconds, seed=0,
                          progress=False, character=specs, height_range=(0.92, 1.08))
        cast, cast_cpu = time.perf_counter() - t, _cpu() - c
        t, c = time.perf_counter(), _cpu()
        baked = api.compose(lib_path, work / "baked" / "SCENE.usda", characters=characters, seconds=seconds, seed=0,
                            progress=False, character=specs, height_range=(0.92, 1.08), reuse=False)
        baked_s, baked_cpu = time.perf_counter() - t, _cpu() - c
        # CPU seconds (this process and its workers): on the loaded shared machine wall time swings with the other jobs
        out["compose_write_s"] = {"without_asset": plain, "with_assets": cast, "ratio": cast / plain,
                                  "cpu_without_asset": plain_cpu, "cpu_with_assets": cast_cpu,
                                  "cpu_ratio": cast_cpu / plain_cpu, "retarget_write_s": res.retarget.report.seconds,
                                  "baked_with_assets": baked_s, "cpu_baked_with_assets": baked_cpu,
                                  "cpu_ratio_baked": baked_cpu / plain_cpu}
        # the plain stage (same seed, library-sized bodies) as the retargeted motions' reference for skating and
        # strikes; the composer with assets places characters by their sizes, so the scenes differ where sizes do
        sources = read_scene_sources(work / "plain" / "SCENE.usda")
        out["scene"] = scene_measures(baked.retarget, sources)
        from usdinteract.patches.tracks import library_tracks

        out["stage_strides"] = stage_strides(work / "cast" / "SCENE.usda", res.scene, library_tracks(library))
        out["stage"] = {**stage_torsos(work / "cast" / "SCENE.usda"),
                        "skating": stage_skating(work / "cast" / "SCENE.usda"),
                        "hits": stage_hits(work / "cast" / "SCENE.usda"),
                        "hits_plain": stage_hits(work / "plain" / "SCENE.usda"),
                        "skating_plain": stage_skating(work / "plain" / "SCENE.usda")}
        # value clips per asset (the default) against the baked form and the plain scene's layers
        out["layer_bytes"] = {"retargeted": {k: int(v) for k, v in res.retarget.report.layer_bytes.items()},
                              "retargeted_baked": {k: int(v) for k, v in baked.retarget.report.layer_bytes.items()},
                              "plain": {p.name: p.stat().st_size for p in sorted((work / "plain").iterdir())
                                        if p.is_file()}}
        issues = api.check(work / "cast" / "SCENE.usda")
        out["check_errors"] = sum(i.is_error for i in issues)
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
