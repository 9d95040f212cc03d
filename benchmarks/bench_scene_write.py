"""Composing and writing crowd scenes: N characters x 60 s at 30 fps from the real composer.

Run: ``.venv/bin/python benchmarks/bench_scene_write.py`` (``--quick``, or
``USDINTERACT_BENCH_QUICK=1`` under ``benchmarks/run.py``, for a small run).

For each N (100, 300, 1,000), in a fresh subprocess so that peak RSS is per
size: the built-in library, its patches (examples/builtin/patterns.toml) and
connectivity table (``prep_s``); ``compose`` on a square arena of about
4 m^2 per character (``compose.composer.default_arena``: the density stays constant as N
grows), seed 0; then ``write_scene`` of the reused (value clip) form, asked to
measure the baked form too (``measure_other_form=True``; production writes skip
it). Reported: wall time of compose and of write (``write_s``: planning +
authoring + saving the reused form; ``baked_size_s``: measuring the baked
form, which ``write_scene`` writes in full up to 200,000 character-frames and
extrapolates above from a written subset, ``baked_size_method``), peak RSS
after composing, after writing and at the end (the floor bakes
its characters in memory), the bytes of both forms, and the floor.

The floor is the same baked joint samples written with bare Sdf calls (one
SkelAnimation spec per character, one ``layer.SetTimeSample`` per animated attribute
and frame, the constant joint scales one default value as the writer authors them, then ``Export`` to a .usdc), measured in the same run on up to 100
characters (best of ``FLOOR_REPEATS`` runs) and scaled linearly to N: the
least it costs to get the crowd's baked motion on disk through Sdf. ``write_over_floor`` < 1 means writing the
whole reused stage is cheaper than merely dumping the baked samples.
``units_mib`` is the value-clip files (``SCENE_units*.usdc`` + manifests).

``--before REV`` measures the code at git revision REV too, size by size
just before the current code (same script, same method, one run): a
``before`` entry and ``write_speedup`` (before's write seconds over now's)
per size.

``write_cpu_s`` / ``floor_cpu_s`` are the same in CPU seconds (``time.process_time``; the write's without
sizing the other form, the floor's best of its repeats), robust to other load where wall seconds are not:
``write_cpu_over_floor``, and with ``--before`` ``write_cpu_speedup``.

Measured (issue 13, the planted-feet pass and the writer's kinematics made cheaper, every layer
byte-identical: forward kinematics components first for the body bounds and the legs, the body prepared
once per timeline, planted_targets' chain one step per rank for both sides, groups of 131,072 scene frames,
the legs solved in place; ``--before 6de423a``, one run, the 2-core machine loaded by other work, load
average 4-7, so the wall floor swung 1.2-1.8x between the two sides): 100 / 300 / 1,000 characters x 60 s,
write CPU 5.82 -> 4.53 s (x2.15 -> x1.57 the floor's CPU), 21.3 -> 14.9 s (x2.93 -> x1.80), 73.5 -> 50.9 s
(x2.80 -> x1.84), i.e. x1.28 / x1.43 / x1.44 less; wall 8.7 -> 7.0 s, 22.0 -> 20.4 s, 120 -> 83 s (x2.6 ->
x1.2, x2.9 -> x1.6, x2.8 -> x1.7 the wall floor, flattered by its swing); the same events and the same bytes
in every layer (value clips 56.3 / 159 / 522 MiB); peak RSS after the write +16 to +23 MiB (4,472 -> 4,495
MiB at 1,000). Where the rest goes (cProfile, 100 x 60 s, 4.5 s CPU): Sdf authoring 0.8 s and saving 0.7 s
of the 112,000 stored timeline frames (111,000 of them re-solved legs: a corrected frame stores every
joint), the plan's junction blends 0.6 s (scipy Rotation products in compose.playback._add_blends,
0.45 s), the planted-feet pass 1.5 s, the body bounds 0.35 s.

Before that (planted feet batched over characters x frames; ``--before 5e364a6``): 100 / 300 / 1,000
characters x 60 s, write 52.1 -> 11.5 s, 77.2 -> 31.6 s, 229 -> 73 s; in CPU seconds, 100 x 60 s: 11.6 ->
5.4 s against a floor of 2.1 s.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIZES = (100, 300, 1000)
SECONDS = 60.0
QUICK_SIZES = (20, 50)
QUICK_SECONDS = 10.0
FLOOR_CHARS = 100
FLOOR_REPEATS = 3
SEED = 0


def _rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def prepare():
    """The built-in library, its patches and connectivity table (what ``usdinteract demo`` composes from)."""
    from usdinteract.actions.build import library_from_builtin
    from usdinteract.connect.build import build_connectivity
    from usdinteract.patches import generate_patches, read_patterns

    lib = library_from_builtin()
    pats = read_patterns(ROOT / "examples" / "builtin" / "patterns.toml", set(lib.labels()))
    patches = generate_patches(lib, pats, workers=1, progress=False)
    table = build_connectivity(lib, patches, progress=False)
    return lib, patches, table


def floor_seconds(lib, scene, n_chars: int, folder: Path, with_cpu: bool = False) -> tuple[float, ...]:
    """Bare Sdf on the first ``n_chars`` characters: (authoring s, saving s) of their baked samples (wall), and
    with ``with_cpu`` the CPU seconds of both (``time.process_time``)."""
    import numpy as np
    from pxr import Sdf, Vt

    from usdinteract.compose.playback import bake_scene

    sub = type(scene)(fps=scene.fps, frames=scene.frames, characters=scene.characters[:n_chars], events=[])
    baked = bake_scene(sub, lib)
    layer = Sdf.Layer.CreateAnonymous(".usdc")
    c0 = time.process_time()
    t0 = time.perf_counter()
    with Sdf.ChangeBlock():
        for i, (_, rot, tr) in enumerate(baked.values()):
            spec = Sdf.CreatePrimInLayer(layer, f"/Scene/Animations/c{i:04d}")
            spec.specifier = Sdf.SpecifierDef
            spec.typeName = "SkelAnimation"
            a_t = Sdf.AttributeSpec(spec, "translations", Sdf.ValueTypeNames.Float3Array)
            a_r = Sdf.AttributeSpec(spec, "rotations", Sdf.ValueTypeNames.QuatfArray)
            a_s = Sdf.AttributeSpec(spec, "scales", Sdf.ValueTypeNames.Half3Array)
            # the joints' scales are constant: one default value, as the writer authors them
            a_s.default = Vt.Vec3hArray.FromNumpy(np.ones((rot.shape[1], 3), dtype=np.float16))
            tr32, rot32 = tr.astype(np.float32), rot.astype(np.float32)
            for f in range(rot.shape[0]):
                layer.SetTimeSample(a_t.path, float(f), Vt.Vec3fArray.FromNumpy(tr32[f]))
                layer.SetTimeSample(a_r.path, float(f), Vt.QuatfArray.FromNumpy(rot32[f]))
    t_author = time.perf_counter() - t0
    t0 = time.perf_counter()
    layer.Export(str(folder / "floor.usdc"))
    t_save = time.perf_counter() - t0
    return (t_author, t_save, time.process_time() - c0) if with_cpu else (t_author, t_save)


def run_one(n: int, seconds: float) -> dict:
    import usdinteract  # noqa: F401
    from usdinteract.compose.composer import compose, default_arena
    from usdinteract.patches.tracks import library_tracks
    from usdinteract.usd.scene_io import write_scene

    t0 = time.perf_counter()
    lib, patches, table = prepare()
    t_prep = time.perf_counter() - t0
    arena = default_arena(n)
    t0 = time.perf_counter()
    scene = compose(lib, patches, table, characters=n, seconds=seconds, arena=arena, seed=SEED,
                    tracks=library_tracks(lib))
    t_compose = time.perf_counter() - t0
    rss_compose = _rss_mib()
    import usdinteract.usd.scene_io as scene_io

    # the write's CPU seconds leave out sizing the other form (measure_other_form), timed apart here
    sizing = []
    other_form = getattr(scene_io, "_other_form_bytes", None)
    if other_form is not None:
        def timed_other_form(*args, **kwargs):
            c = time.process_time()
            try:
                return other_form(*args, **kwargs)
            finally:
                sizing.append(time.process_time() - c)
        scene_io._other_form_bytes = timed_other_form
    with tempfile.TemporaryDirectory() as d:
        c0 = time.process_time()
        t0 = time.perf_counter()
        rep = write_scene(scene, lib, Path(d) / "SCENE.usda", measure_other_form=True)
        t_write_call = time.perf_counter() - t0
        cpu_write = time.process_time() - c0 - sum(sizing)
        rss_write = _rss_mib()
        k = min(len(scene.characters), FLOOR_CHARS)
        # the floor's best of FLOOR_REPEATS (a sub-second run is at the mercy of other load): the lowest
        # floor never flatters the write (in wall and in CPU seconds apart)
        floors = [floor_seconds(lib, scene, k, Path(d), with_cpu=True) for _ in range(FLOOR_REPEATS)]
        f_author, f_save, _ = min(floors, key=lambda f: f[0] + f[1])
        f_cpu = min(f[2] for f in floors)
    scale = len(scene.characters) / k
    floor = (f_author + f_save) * scale
    return {
        "characters": len(scene.characters), "requested": n, "frames": scene.frames, "arena_m": list(arena),
        "events": len(scene.events), "segments": rep.segments, "interaction_share": round(scene.interaction_share(), 3),
        "blends": rep.blends, "prep_s": round(t_prep, 2), "compose_s": round(t_compose, 2),
        "write_s": round(rep.seconds, 2), "baked_size_s": round(rep.seconds_other_form, 2),
        "write_call_s": round(t_write_call, 2),
        "floor_baked_sdf_s": round(floor, 2), "floor_author_s": round(f_author * scale, 2),
        "floor_save_s": round(f_save * scale, 2), "floor_measured_on": k,
        "write_over_floor": round(rep.seconds / floor, 3),
        "write_cpu_s": round(cpu_write, 2), "floor_cpu_s": round(f_cpu * scale, 2),
        "write_cpu_over_floor": round(cpu_write / (f_cpu * scale), 3),
        "peak_rss_compose_mib": round(rss_compose, 1), "peak_rss_write_mib": round(rss_write, 1),
        "peak_rss_mib": round(_rss_mib(), 1),
        "bytes_reused": rep.bytes_reused, "bytes_baked": rep.bytes_baked,
        "baked_size_method": rep.baked_size_method, "size_ratio": round(rep.size_ratio, 1),
        "layer_bytes": rep.layer_bytes,
    }


def _measure(n: int, seconds: float, tree: Path | None = None) -> dict:
    """:func:`run_one` in a fresh subprocess, on this checkout's package or on ``tree``'s."""
    env = dict(os.environ, PYTHONPATH=str(tree)) if tree is not None else None
    res = subprocess.run([sys.executable, __file__, "--one", str(n), str(seconds)], capture_output=True,
                         text=True, cwd=tree or ROOT, env=env)
    if res.returncode:
        raise RuntimeError(f"{n} characters failed{f' at {tree}' if tree else ''}:\n{res.stderr[-3000:]}")
    r = json.loads(res.stdout.strip().splitlines()[-1])
    r["units_mib"] = round(sum(b for k, b in r["layer_bytes"].items() if k.startswith("units")) / 2 ** 20, 3)
    return r


def main(quick: bool | None = None, before: str | None = None) -> dict:
    if quick is None:
        quick = os.environ.get("USDINTERACT_BENCH_QUICK", "") not in ("", "0")
    sizes, seconds = (QUICK_SIZES, QUICK_SECONDS) if quick else (SIZES, SECONDS)
    out = {}
    if before:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from worktree import git_worktree  # beside this file
        where = git_worktree(before, "bench_scene_write_tree_")
    else:
        where = contextlib.nullcontext()
    with where as tree:
        for n in sizes:
            if tree is not None:
                b = _measure(n, seconds, tree)
                print(f"  before ({before}): write {b['write_s']:.2f} s vs floor {b['floor_baked_sdf_s']:.2f} s "
                      f"(x{b['write_over_floor']:.2f}; CPU {b['write_cpu_s']:.2f} s vs {b['floor_cpu_s']:.2f} s, "
                      f"x{b['write_cpu_over_floor']:.2f}), value clips {b['units_mib']:.2f} MiB", flush=True)
            r = _measure(n, seconds)
            if tree is not None:
                r["before"] = {"rev": before, **b}
                r["write_speedup"] = round(b["write_s"] / max(r["write_s"], 1e-9), 2)
                r["write_cpu_speedup"] = round(b["write_cpu_s"] / max(r["write_cpu_s"], 1e-9), 2)
            out[str(n)] = r
            _print(r)
    return out


def _print(r: dict) -> None:
    mib = 2 ** 20
    print(f"{r['characters']:5d} chars x {r['frames']} frames on {r['arena_m'][0]:g} m square: "
          f"compose {r['compose_s']:.1f} s ({r['events']} events, share {r['interaction_share']:.0%}), "
          f"write {r['write_s']:.2f} s (+{r['baked_size_s']:.2f} s sizing the baked form) vs floor "
          f"{r['floor_baked_sdf_s']:.2f} s (x{r['write_over_floor']:.2f}; CPU {r['write_cpu_s']:.2f} s vs "
          f"{r['floor_cpu_s']:.2f} s, x{r['write_cpu_over_floor']:.2f}); peak RSS "
          f"{r['peak_rss_compose_mib']:.0f} MiB after compose, {r['peak_rss_write_mib']:.0f} after write, "
          f"{r['peak_rss_mib']:.0f} with the floor; reused {r['bytes_reused'] / mib:.2f} MiB vs baked "
          f"{r['bytes_baked'] / mib:.1f} MiB (x{r['size_ratio']}, {r['baked_size_method']}); value clips "
          f"{r['units_mib']:.2f} MiB" + (f"; write x{r['write_speedup']} faster than before "
                                        f"(CPU x{r['write_cpu_speedup']})" if "write_speedup" in r else ""), flush=True)


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--one":
        print(json.dumps(run_one(int(sys.argv[2]), float(sys.argv[3]))))
    else:
        argv = sys.argv[1:]
        main(quick="--quick" in argv or None, before=argv[argv.index("--before") + 1] if "--before" in argv else None)
