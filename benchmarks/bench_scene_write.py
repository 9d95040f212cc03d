"""Scene writer at crowd scale: N characters x 60 s at 30 fps of random built-in unit sequences.

Run: ``.venv/bin/python benchmarks/bench_scene_write.py`` (or ``make bench``).

For each N (100, 300, 1,000), in a fresh subprocess (so peak RSS is per size):
write time of the reused (value clip) form, peak RSS, bytes of the reused
form and of the baked form (``write_scene`` writes the baked form for small
scenes and extrapolates it from a written subset above 200,000
character-frames; the method is reported), and the floor: the same baked
joint samples written with a bare loop of ``layer.SetTimeSample`` on one
SkelAnimation per character (measured on up to 100 characters and scaled
linearly to N), in the same run. The ratio write/floor says what writing a
whole crowd costs against merely baking it.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SIZES = (100, 300, 1000)
SECONDS = 60.0
FPS = 30.0
FLOOR_CHARS = 100


def synthetic_scene(n: int, seconds: float = SECONDS, seed: int = 0):
    """N characters on a grid, each chaining random units (each continues where the last ended)."""
    import numpy as np

    from usdinteract.actions.build import library_from_builtin
    from usdinteract.compose.scene import Scene, SceneCharacter, Segment
    from usdinteract.motion.clip import yaw_rotation
    from usdinteract.patches.bake import place_clip

    lib = library_from_builtin()
    names = [u.name for u in lib.units if u.start_pose == u.end_pose == "pose_0"]
    ends = {}
    for u in names:
        c = place_clip(lib.unit_motion(lib.unit(u)), 0.0, 0.0, 0.0)
        ends[u] = (c.root_positions()[-1], float(c.headings()[-1]), c.num_frames)
    rng = np.random.default_rng(seed)
    frames = int(round(seconds * FPS))
    cols = int(np.ceil(np.sqrt(n)))
    chars = []
    for i in range(n):
        x, z, yaw = 4.0 * (i % cols), 4.0 * (i // cols), float(rng.uniform(-np.pi, np.pi))
        t, segs = 0, []
        while t < frames:
            u = names[int(rng.integers(len(names)))]
            segs.append(Segment(u, t, x, z, yaw))
            g, h, nf = ends[u]
            d = yaw_rotation(yaw).apply(g[None])[0]
            x, z, yaw = x + float(d[0]), z + float(d[2]), yaw + h
            t += nf
        chars.append(SceneCharacter(f"c{i:04d}", segs))
    return lib, Scene(fps=FPS, frames=frames, characters=chars, events=[], seed=seed)


def floor_seconds(lib, scene, n_chars: int) -> float:
    """Bare Sdf: the same baked samples, one SetTimeSample per attribute and frame."""
    import numpy as np
    from pxr import Sdf, Vt

    from usdinteract.usd.scene_io import bake_scene

    sub = type(scene)(fps=scene.fps, frames=scene.frames, characters=scene.characters[:n_chars], events=[])
    baked = bake_scene(sub, lib)
    layer = Sdf.Layer.CreateAnonymous(".usdc")
    t0 = time.perf_counter()
    with Sdf.ChangeBlock():
        for i, (_, rot, tr) in enumerate(baked.values()):
            spec = Sdf.CreatePrimInLayer(layer, f"/Scene/Animations/c{i:04d}")
            spec.specifier = Sdf.SpecifierDef
            spec.typeName = "SkelAnimation"
            a_t = Sdf.AttributeSpec(spec, "translations", Sdf.ValueTypeNames.Float3Array)
            a_r = Sdf.AttributeSpec(spec, "rotations", Sdf.ValueTypeNames.QuatfArray)
            a_s = Sdf.AttributeSpec(spec, "scales", Sdf.ValueTypeNames.Half3Array)
            ones = Vt.Vec3hArray.FromNumpy(np.ones((rot.shape[1], 3), dtype=np.float16))
            tr32, rot32 = tr.astype(np.float32), rot.astype(np.float32)
            for f in range(rot.shape[0]):
                layer.SetTimeSample(a_t.path, float(f), Vt.Vec3fArray.FromNumpy(tr32[f]))
                layer.SetTimeSample(a_r.path, float(f), Vt.QuatfArray.FromNumpy(rot32[f]))
                layer.SetTimeSample(a_s.path, float(f), ones)
    return time.perf_counter() - t0


def run_one(n: int) -> dict:
    import usdinteract  # noqa: F401
    from usdinteract.usd.scene_io import write_scene

    t0 = time.perf_counter()
    lib, scene = synthetic_scene(n)
    t_scene = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        rep = write_scene(scene, lib, Path(d) / "SCENE.usda")
        t_write = time.perf_counter() - t0
    k = min(n, FLOOR_CHARS)
    floor = floor_seconds(lib, scene, k) * n / k
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    return {
        "characters": n, "frames": scene.frames, "segments": rep.segments,
        "synthetic_scene_s": round(t_scene, 3), "write_s": round(t_write, 3),
        "write_form_s": round(rep.seconds, 3), "baked_size_s": round(rep.seconds_other_form, 3), "floor_baked_sdf_s": round(floor, 3),
        "floor_measured_on": k, "write_over_floor": round(rep.seconds / floor, 3),
        "peak_rss_mib": round(peak, 1), "bytes_reused": rep.bytes_reused, "bytes_baked": rep.bytes_baked,
        "baked_size_method": rep.baked_size_method, "size_ratio": round(rep.size_ratio, 1),
        "layer_bytes": rep.layer_bytes,
    }


def main() -> dict:
    out = {}
    for n in SIZES:
        res = subprocess.run([sys.executable, __file__, "--one", str(n)], capture_output=True, text=True, check=True)
        r = json.loads(res.stdout.strip().splitlines()[-1])
        out[str(n)] = r
        print(f"{n:5d} chars x {r['frames']} frames: write {r['write_form_s']:.2f} s (+{r['baked_size_s']:.2f} s sizing) (floor {r['floor_baked_sdf_s']:.2f} s, "
              f"ratio {r['write_over_floor']:.3f}), peak {r['peak_rss_mib']:.0f} MiB, "
              f"reused {r['bytes_reused'] / 2**20:.2f} MiB vs baked {r['bytes_baked'] / 2**20:.1f} MiB "
              f"(x{r['size_ratio']}, {r['baked_size_method']})", flush=True)
    return out


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--one":
        print(json.dumps(run_one(int(sys.argv[2]))))
    else:
        main()
