"""Preview renderer speed: seconds per 1280x720 frame for 1, 10 and 100 characters; a long composed shot.

Baseline, measured in the same run: the same scenes at 320x180 (16x fewer
pixels). The ratio shows how the cost scales with resolution; the budget is
0.5 s per 1280x720 frame with 100 characters on one core. Rendering only
(capsule ray casting, z-buffer, shading, ground, shadows); PNG encoding is
reported separately.

Long shot (skip with ``--no-long-shot``): the built-in pipeline composes 50
characters x 20 s (601 frames), writes the layered scene (instanced SkelRoots,
value clips), and ``render_preview`` writes the 1280x720 PNG sequence, the GIF
and the contact sheet with its default workers; budget: well under a minute.
Reported with the CPU seconds of this process and its workers, and the
load average (the wall time depends on what else runs on the machine).

    .venv/bin/python benchmarks/bench_render.py [--no-long-shot]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as the budget says
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import resource  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import usdinteract  # noqa: E402, F401
from usdinteract.palette import character_colors  # noqa: E402
from usdinteract.preview.camera import shot_cameras  # noqa: E402
from usdinteract.preview.render import GroundCache, render_frame  # noqa: E402
from usdinteract.preview.scene import read_scene  # noqa: E402
from usdinteract.preview.shot import ShotGeometry  # noqa: E402
from usdinteract.preview.synthetic import write_crowd  # noqa: E402
from usdinteract.preview.write import write_image  # noqa: E402

FRAMES = 6
BUDGET = 0.5
LONG_BUDGET = 60.0
ROOT = Path(__file__).resolve().parents[1]


def _crowd(n: int, seed: int = 0) -> list[tuple[tuple[float, float, float], float, float]]:
    """n characters on a jittered grid ~1.6 m apart, random headings, some walking."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    out = []
    for i in range(n):
        r, c = divmod(i, side)
        x = (c - (side - 1) / 2) * 1.6 + rng.uniform(-0.3, 0.3)
        z = (r - (side - 1) / 2) * 1.6 + rng.uniform(-0.3, 0.3)
        out.append(((float(x), 0.0, float(z)), float(rng.uniform(-np.pi, np.pi)), float(rng.uniform(0, 0.02))))
    return out


def _time_render(geo: ShotGeometry, size: tuple[int, int]) -> tuple[float, float]:
    """Median seconds per frame (render; PNG write) over FRAMES frames; fixed camera like the auto shot."""
    cam = shot_cameras(geo.positions.reshape(-1, 3), 1, size, "auto")[0]
    colors = character_colors(len(geo.tracks.characters), linear=True)
    ground = GroundCache()
    render_frame(cam, geo.capsules(0), colors, geo.shadows(0), ground)  # warm-up: ground cache, imports
    rs, ws = [], []
    with tempfile.TemporaryDirectory() as d:
        for i in range(FRAMES):
            t0 = time.perf_counter()
            buf = render_frame(cam, geo.capsules(i), colors, geo.shadows(i), ground)
            t1 = time.perf_counter()
            write_image(Path(d) / "f.png", buf.rgb)
            t2 = time.perf_counter()
            rs.append(t1 - t0)
            ws.append(t2 - t1)
    return float(np.median(rs)), float(np.median(ws))


def _cpu_seconds() -> float:
    """User + system CPU seconds of this process and its finished children (the render workers)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def long_shot(characters: int = 50, seconds: float = 20.0) -> dict:
    """Compose and write a scene with the built-in pipeline, then time its preview with --gif --sheet."""
    from usdinteract.actions.build import library_from_builtin
    from usdinteract.compose.composer import compose
    from usdinteract.connect.build import build_connectivity
    from usdinteract.patches import generate_patches, read_patterns
    from usdinteract.preview import render_preview
    from usdinteract.usd.library_io import write_library
    from usdinteract.usd.patches_io import write_patches
    from usdinteract.usd.scene_io import write_scene

    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        lib = library_from_builtin()
        pats = generate_patches(lib, read_patterns(ROOT / "examples" / "builtin" / "patterns.toml", set(lib.labels())),
                                workers=1, progress=False)
        table = build_connectivity(lib, pats, progress=False)
        sc = compose(lib, pats, table, characters=characters, seconds=seconds, arena=(10.0, 10.0), seed=0)
        lib_path, scene_path = Path(d) / "LIB.usda", Path(d) / "SCENE.usda"
        write_library(lib, lib_path)
        write_patches(lib_path, lib, pats)
        write_scene(sc, lib, scene_path, library_path=lib_path, baked_size="extrapolate")
        build = time.perf_counter() - t0
        load0 = os.getloadavg()[0]
        c0, t0 = _cpu_seconds(), time.perf_counter()
        res = render_preview(scene_path, Path(d) / "preview", gif=True, sheet=True, progress=False)
        wall, cpu = time.perf_counter() - t0, _cpu_seconds() - c0
        gif_bytes = res.gif.stat().st_size
        render = float(np.median([s.seconds for s in res.stats]))
    n = len(res.frames)
    ok = "ok" if wall < LONG_BUDGET else f"OVER BUDGET ({LONG_BUDGET:.0f} s)"
    print(f"long shot: {len(res.characters)} chars x {n} frames 1280x720 + GIF ({res.gif_frames} frames, "
          f"{gif_bytes / 1e6:.1f} MB) + sheet: {wall:.1f} s wall, {cpu:.1f} s CPU on {res.workers} workers "
          f"({1000 * cpu / n:.0f} ms CPU/frame, render {1000 * render:.0f} ms), load avg {load0:.1f}  {ok}  "
          f"[scene built in {build:.1f} s]")
    return {"characters": len(res.characters), "frames": n, "wall_s": wall, "cpu_s": cpu, "workers": res.workers,
            "gif_frames": res.gif_frames, "gif_bytes": gif_bytes, "render_s_per_frame": render, "load_avg": load0,
            "build_s": build}


def main(argv: list[str] | None = None) -> dict:
    argv = [] if argv is None else argv
    results: dict = {}
    with tempfile.TemporaryDirectory() as d:
        for n in (1, 10, 100):
            path = write_crowd(Path(d) / f"crowd{n}.usda", _crowd(n), n_frames=FRAMES)
            geo = ShotGeometry(read_scene(path))
            base, _ = _time_render(geo, (320, 180))
            full, png = _time_render(geo, (1280, 720))
            caps = len(geo.capsules(0).radius)
            ok = "ok" if n < 100 or full < BUDGET else f"OVER BUDGET ({BUDGET} s)"
            print(f"{n:4d} chars ({caps:5d} capsules): 1280x720 {full:.3f} s/frame  "
                  f"320x180 baseline {base:.3f} s/frame  ratio {full / base:5.2f}  "
                  f"(png write {png:.3f} s)  {ok}")
            results[n] = {"capsules": caps, "s_per_frame_1280x720": full, "s_per_frame_320x180": base,
                          "ratio": full / base, "png_write_s": png}
    if "--no-long-shot" not in argv:
        results["long_shot"] = long_shot()
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
