"""Hits that land (issue 11): the share of hit reactions whose blow is within 0.15 m of the struck bone.

Run: ``.venv/bin/python benchmarks/bench_strikes.py`` (``--quick``: one 12 x 4 s scene). Builds the built-in
library the way ``make demo`` does (``api.build_library(builtin=True)``, ``examples/builtin/patterns.toml``,
``api.connect``), then composes the demo's 50 x 20 s scene (seed 0) and 30 x 20 s crowd and hero scenes
(seeds 1-3), and reads every share back from the written stages (``usdinteract.usd.strikes``): the library's
patches, each scene's played hits, and the evaded blows' distance to the nearest target joint against the
search's miss band.

Measured on the 2-core shared machine, at f6906d4 (with planted feet in playback): patches 60/60 (100 %,
farthest 0.137 m; before afa154d 54/60, 90 %, farthest 0.193 m), demo scene 121/122 (99.2 %; before 125/132,
94.7 %), 30 x 20 s crowd seeds 1-3 100 / 98.6 / 100 %, hero 100 / 98.2 / 98.3 %. What still misses is a low
kick on a partner whose planted feet playback holds through a junction 2 frames before the blow.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

import usdinteract  # noqa: F401
from usdinteract import api
from usdinteract.patches.search import MISS_BAND
from usdinteract.usd.strikes import landing_share, stage_strikes

ROOT = Path(__file__).resolve().parent.parent


def _line(name: str, root: Path) -> str:
    hits = stage_strikes(root)
    misses = np.array([s.distance for s in stage_strikes(root, misses=True)])
    worst = max(hits, key=lambda s: s.distance) if hits else None
    band = np.mean((misses >= MISS_BAND[0]) & (misses <= MISS_BAND[1])) if misses.size else float("nan")
    share = landing_share(hits)
    return (f"{name:<22} hits {sum(s.lands for s in hits)}/{len(hits)} "
            f"({100 * share if share is not None else float('nan'):.1f} %), farthest "
            f"{worst.distance if worst else float('nan'):.3f} m ({worst.where.rsplit('/', 1)[-1] if worst else '-'}); "
            f"evaded {misses.size}, in the miss band {100 * band:.1f} %")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        lib = Path(tmp) / "lib" / "LIB.usda"
        api.build_library(lib, builtin=True)
        api.build_patches(lib, ROOT / "examples" / "builtin" / "patterns.toml", workers=1, progress=False,
                          say=print)
        api.connect(lib, progress=False)
        print(_line("patches", lib))
        runs = [("demo 50x20s", 50, 20.0, 0, False)]
        runs += [(f"{'hero' if h else 'crowd'} 30x20s seed {s}", 30, 20.0, s, h) for h in (False, True)
                 for s in (1, 2, 3)]
        if args.quick:
            runs = [("quick 12x4s", 12, 4.0, 0, False)]
        for name, n, secs, seed, hero in runs:
            out = Path(tmp) / name.replace(" ", "_") / "SCENE.usda"
            api.compose(lib, out, characters=n, seconds=secs, seed=seed, hero=hero, progress=False, workers=1)
            print(_line(name, out), flush=True)


if __name__ == "__main__":
    main()
