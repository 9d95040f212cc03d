"""BVH import speed: read_bvh against bvhio and pybvh on the 22 real Bandai clips.

Run: .venv/bin/python benchmarks/bench_bvh_import.py

Every reader's time includes parsing and world joint positions for every frame
(read_bvh: parse + Euler->quat + rest-pose choice + the clip's FK; bvhio:
readAsHierarchy + loadPose/PositionWorld per frame, its only FK path; pybvh:
read_bvh_file + joint_positions()). pybvh refuses position channels below the
root, which every Bandai joint has, so it is timed on copies with those
(constant = OFFSET) channels stripped, written to a temp dir outside the repo;
read_bvh is timed on the same stripped copies for a like-for-like ratio. Best of 3.
"""

from __future__ import annotations

import re
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
BANDAI = ROOT.parent / "shared" / "mocap" / "bandai-namco-research-motiondataset-1"


def _strip_child_positions(src: Path, dst: Path) -> None:
    """Drop the position channels of every joint but the root (data columns too)."""
    lines = src.read_text().splitlines()
    keep: list[bool] = []
    out: list[str] = []
    first = True
    i = 0
    while not lines[i].strip().startswith("MOTION"):
        ln = lines[i]
        w = ln.split()
        if w and w[0] == "CHANNELS":
            chans = w[2:]
            if first:
                keep += [True] * len(chans)
                first = False
            else:
                mask = [not c.endswith("position") for c in chans]
                keep += mask
                kept = [c for c, m in zip(chans, mask, strict=True) if m]
                ln = re.sub(r"CHANNELS.*", f"CHANNELS {len(kept)} {' '.join(kept)}", ln)
        out.append(ln)
        i += 1
    out += lines[i : i + 3]
    for ln in lines[i + 3 :]:
        if ln.strip():
            vals = ln.split()
            out.append(" ".join(v for v, k in zip(vals, keep, strict=True) if k))
    dst.write_text("\n".join(out) + "\n")


def _best(fn, files: list[Path], repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for f in files:
            fn(f)
        best = min(best, time.perf_counter() - t)
    return best


def main() -> dict:
    from usdinteract.motion import read_bvh

    files = sorted(BANDAI.glob("*.bvh"))
    if not files:
        print(f"no BVH files at {BANDAI}")
        return {"skipped": True}

    def ours(f: Path) -> None:
        _ = read_bvh(f, fps=None).positions

    results: dict[str, dict] = {}
    frames = sum(read_bvh(f, fps=None).num_frames for f in files)
    t_ours = _best(ours, files)
    results["read_bvh"] = {"seconds": t_ours, "frames_per_s": frames / t_ours, "ratio_vs_read_bvh": 1.0}

    try:
        import bvhio

        def bvhio_read(f: Path) -> None:
            h = bvhio.readAsHierarchy(str(f))
            joints = [j for j, _, _ in h.layout()]
            for fr in range(len(h.Keyframes) if h.Keyframes else 1):
                h.loadPose(fr)
                _ = [j.PositionWorld for j in joints]

        t = _best(bvhio_read, files)
        results["bvhio"] = {"seconds": t, "frames_per_s": frames / t, "ratio_vs_read_bvh": t / t_ours}
    except ImportError:
        results["bvhio"] = {"error": "not installed"}

    try:
        import pybvh

        with tempfile.TemporaryDirectory() as tmp:
            stripped = []
            for f in files:
                dst = Path(tmp) / f.name
                _strip_child_positions(f, dst)
                stripped.append(dst)

            def pybvh_read(f: Path) -> None:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    _ = pybvh.read_bvh_file(f, world_up="+y").joint_positions()

            try:
                pybvh.read_bvh_file(files[0], world_up="+y")
                original_ok = "reads the originals"
            except ValueError as e:
                original_ok = f"rejects the originals: {str(e).split(': ')[-1][:70]}"
            t_ours_s = _best(ours, stripped)
            t = _best(pybvh_read, stripped)
            results["read_bvh (stripped)"] = {
                "seconds": t_ours_s, "frames_per_s": frames / t_ours_s, "ratio_vs_read_bvh": 1.0,
            }
            results["pybvh (stripped)"] = {
                "seconds": t, "frames_per_s": frames / t, "ratio_vs_read_bvh": t / t_ours_s, "note": original_ok,
            }
    except ImportError:
        results["pybvh"] = {"error": "not installed"}

    print(f"{len(files)} clips, {frames} frames; best of 3; time includes world positions of every frame")
    print(f"{'reader':<22}{'seconds':>10}{'frames/s':>12}{'x read_bvh time':>17}")
    for k, v in results.items():
        if "seconds" in v:
            print(f"{k:<22}{v['seconds']:>10.3f}{v['frames_per_s']:>12.0f}{v['ratio_vs_read_bvh']:>17.1f}")
        else:
            print(f"{k:<22}  {v['error']}")
    for v in results.values():
        if "note" in v:
            print(f"note: pybvh {v['note']}")
    return {"frames": frames, **results}


if __name__ == "__main__":
    main()
