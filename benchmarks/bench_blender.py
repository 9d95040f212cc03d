"""What other tools pay for a crowd: Blender import of the default and the instanceable form; package vs folder.

Run: ``.venv/bin/python benchmarks/bench_blender.py`` (``--quick``, or ``USDINTERACT_BENCH_QUICK=1`` under
``benchmarks/run.py``, for 20 characters x 10 s).

One scene, 100 characters x 60 s at 30 fps (the built-in library, its patches and connectivity, seed 0,
``default_arena``), written twice from the same composed Scene: the default form (every character its own
SkelRoot) and ``instanceable=True``. Reported per form: bytes of its layers (the library's not counted), and
Blender's import of it (``bpy`` 5.0.1 in its own Python, ``tests/blender_probe.py`` in a fresh process each):
import seconds, peak RSS of the Blender process (MiB, minus the same process importing nothing: ``empty``),
armatures, actions, meshes, and seconds to step through 60 frames (every armature and skinned mesh evaluated).
The baseline is the default form: ratios are instanceable over default.

Then ``usdinteract package`` of the default form: the .usdz's bytes and the scene folder's plus the library
folder's (what the package holds), and the time to open each (``Usd.Stage.Open`` + a full traversal + every
character's joints at one frame through UsdSkel), in a fresh process, best of 3; ratio package over folder.
Blender parts are skipped (reported ``None``) when no Python with bpy is found (``USDINTERACT_BLENDER_PYTHON``
or ``.venv-blender``, as ``make bench`` installs it).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROBE = ROOT / "tests" / "blender_probe.py"
CHARACTERS, SECONDS = 100, 60.0
QUICK = (20, 10.0)
PLAY_FRAMES = 60
SEED = 0

_OPEN = """
import sys, time
t0 = time.perf_counter()
from pxr import Usd, UsdGeom, UsdSkel
import usdinteract
t1 = time.perf_counter()
stage = Usd.Stage.Open(sys.argv[1])
n = sum(1 for _ in stage.Traverse())
cache, xf = UsdSkel.Cache(), UsdGeom.XformCache(Usd.TimeCode(30))
for root in stage.GetPrimAtPath('/Scene/Characters').GetChildren():
    cache.Populate(UsdSkel.Root(root), Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate))
for p in Usd.PrimRange(stage.GetPrimAtPath('/Scene/Characters'), Usd.TraverseInstanceProxies()):
    if p.IsA(UsdSkel.Skeleton):
        cache.GetSkelQuery(UsdSkel.Skeleton(p)).ComputeJointSkelTransforms(Usd.TimeCode(30))
print(time.perf_counter() - t1, n)
"""


def blender_python() -> str | None:
    env = os.environ.get("USDINTERACT_BLENDER_PYTHON")
    for py in ([env] if env else [str(ROOT / ".venv-blender" / "bin" / "python")]):
        if py and Path(py).exists() and subprocess.run([py, "-c", "import bpy"], capture_output=True).returncode == 0:
            return py
    return None


def blender_import(py: str, stage: Path | None, work: Path) -> dict:
    """The probe's report for ``stage`` (None: an empty file, the process's own baseline)."""
    if stage is None:
        stage = work / "empty.usda"
        stage.write_text("#usda 1.0\n")
    req, out = work / "req.json", work / "out.json"
    req.write_text(json.dumps({"stage": str(stage), "frames": {}, "play": list(range(PLAY_FRAMES))}))
    r = subprocess.run([py, str(PROBE), str(req), str(out)], capture_output=True, text=True, timeout=3600)
    if r.returncode:
        raise RuntimeError(f"Blender import of {stage} failed:\n{r.stderr[-3000:]}")
    rep = json.loads(out.read_text())
    return {"import_s": round(rep["import_seconds"], 2), "peak_rss_mib": round(rep["max_rss_mb"], 1),
            "armatures": len(rep["armatures"]), "actions": rep["actions"], "meshes": len(rep["meshes"]),
            "play_60_frames_s": round(rep["play_seconds"], 2)}


def open_seconds(root: Path, repeat: int = 3) -> tuple[float, int]:
    best, prims = float("inf"), 0
    for _ in range(repeat):
        r = subprocess.run([sys.executable, "-c", _OPEN, str(root)], capture_output=True, text=True, check=True)
        t, prims = r.stdout.split()
        best = min(best, float(t))
    return best, int(prims)


def folder_bytes(*folders: Path) -> int:
    return sum(p.stat().st_size for f in folders for p in f.rglob("*") if p.is_file())


def main(quick: bool | None = None) -> dict:
    import usdinteract  # noqa: F401
    from usdinteract import api
    from usdinteract.usd.library_io import read_library
    from usdinteract.usd.scene_io import layer_files, write_scene

    if quick is None:
        quick = os.environ.get("USDINTERACT_BENCH_QUICK", "") not in ("", "0")
    n, seconds = QUICK if quick else (CHARACTERS, SECONDS)
    py = blender_python()
    out: dict = {"characters": n, "seconds": seconds, "blender": py is not None}
    with tempfile.TemporaryDirectory(prefix="bench_blender_") as d:
        d = Path(d)
        lib = d / "lib" / "LIB.usda"
        api.build_library(lib, builtin=True, progress=False)
        api.build_patches(lib, ROOT / "examples" / "builtin" / "patterns.toml", progress=False)
        api.connect(lib, progress=False)
        t0 = time.perf_counter()
        res = api.compose(lib, d / "default" / "SCENE.usda", characters=n, seconds=seconds, seed=SEED, progress=False)
        out["compose_and_write_s"] = round(time.perf_counter() - t0, 2)
        inst = write_scene(res.scene, read_library(lib), d / "instanceable" / "SCENE.usda", library_path=lib,
                           instanceable=True)
        forms = {"default": res.report.root, "instanceable": inst.root}
        for form, root in forms.items():
            out[form] = {"bytes": sum(p.stat().st_size for p in layer_files(root))}
        out["bytes_ratio"] = round(out["instanceable"]["bytes"] / out["default"]["bytes"], 3)
        if py is not None:
            work = d / "blender"
            work.mkdir()
            out["empty"] = blender_import(py, None, work)
            for form, root in forms.items():
                out[form].update(blender_import(py, root, work))
                out[form]["rss_over_empty_mib"] = round(out[form]["peak_rss_mib"] - out["empty"]["peak_rss_mib"], 1)
            for key in ("import_s", "rss_over_empty_mib", "play_60_frames_s"):
                out[f"{key}_ratio"] = round(out["instanceable"][key] / max(out["default"][key], 1e-9), 3)
        pkg = api.package(forms["default"], d / "pkg" / "SCENE.usdz")
        out["package_bytes"] = pkg.bytes
        out["folders_bytes"] = folder_bytes(forms["default"].parent, lib.parent)
        out["package_files"] = len(pkg.files)
        t_pkg, prims_pkg = open_seconds(pkg.output)
        t_dir, prims_dir = open_seconds(forms["default"])
        assert prims_pkg == prims_dir, (prims_pkg, prims_dir)
        out.update(package_open_s=round(t_pkg, 3), folder_open_s=round(t_dir, 3), prims=prims_dir,
                   package_bytes_ratio=round(pkg.bytes / out["folders_bytes"], 3),
                   package_open_ratio=round(t_pkg / t_dir, 3))
    mib = 2 ** 20
    for form in ("default", "instanceable"):
        r = out[form]
        line = f"{n} characters x {seconds:g} s, {form}: {r['bytes'] / mib:.2f} MiB"
        if py is not None:
            line += (f"; Blender import {r['import_s']:.2f} s, +{r['rss_over_empty_mib']:.0f} MiB RSS over an empty "
                     f"import, {r['armatures']} armatures / {r['actions']} actions / {r['meshes']} meshes, "
                     f"{PLAY_FRAMES} frames played in {r['play_60_frames_s']:.2f} s")
        print(line, flush=True)
    print(f"package: {out['package_bytes'] / mib:.2f} MiB .usdz ({out['package_files']} files) vs folders "
          f"{out['folders_bytes'] / mib:.2f} MiB (x{out['package_bytes_ratio']}); open + traverse + joints "
          f"{out['package_open_s']:.3f} s vs {out['folder_open_s']:.3f} s (x{out['package_open_ratio']})", flush=True)
    return out


if __name__ == "__main__":
    print(json.dumps(main(quick="--quick" in sys.argv[1:] or None), indent=1))
