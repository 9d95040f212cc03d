"""Preview renderer speed: seconds per 1280x720 frame for 1, 10 and 100 characters.

Baseline, measured in the same run: the same scenes at 320x180 (16x fewer
pixels). The ratio shows how the cost scales with resolution; the budget is
0.5 s per 1280x720 frame with 100 characters on one core. Rendering only
(capsule ray casting, z-buffer, shading, ground, shadows); PNG encoding is
reported separately.

    .venv/bin/python benchmarks/bench_render.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as the budget says
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import usdinteract  # noqa: E402, F401
from usdinteract.preview.camera import shot_cameras  # noqa: E402
from usdinteract.preview.render import GroundCache, character_colors, render_frame  # noqa: E402
from usdinteract.preview.scene import read_scene  # noqa: E402
from usdinteract.preview.shot import ShotGeometry  # noqa: E402
from usdinteract.preview.synthetic import write_crowd  # noqa: E402
from usdinteract.preview.write import write_image  # noqa: E402

FRAMES = 6
BUDGET = 0.5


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


def main() -> dict:
    results = {}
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
    return results


if __name__ == "__main__":
    main()
