"""A synthetic patch set of any size from real patches, for benchmarks and scale tests.

Copies of the given patches with jittered initial conditions (r, theta1,
theta2), character 2's timing shifted by whole frames (so durations vary),
and each actor's units and poses renamed into one of ``n_variants`` variants
(aliases sharing the same tracks), so pose and action keys vary the way a
larger library's would while every trajectory stays a real one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from ..patches.patch import InteractionPatch, PatchActor
from ..patches.tracks import UnitTrack
from .geometry import configs_from_roots, patch_geometry


def synthetic_patches(patches: Sequence[InteractionPatch], tracks: dict[str, UnitTrack], n: int, *,
                      seed: int = 0, n_variants: int | None = None,
                      ) -> tuple[list[InteractionPatch], dict[str, UnitTrack]]:
    """(n patches, tracks including the aliased units); deterministic for a seed.

    ``n_variants`` defaults to n / 25, which keeps about 25 pose-compatible
    partners per patch and character whatever the size.
    """
    rng = np.random.default_rng(seed)
    nv = max(1, n_variants if n_variants is not None else n // 25)
    out_tracks = dict(tracks)
    out = []
    for k in range(n):
        base = patches[int(rng.integers(len(patches)))]
        fps = base.fps
        shift = int(rng.integers(0, 5))
        actors = []
        ends = []
        for a in base.actors:
            v = int(rng.integers(nv))
            names = []
            for u in a.units:
                alias = f"{u}~{v}"
                if alias not in out_tracks:
                    t = tracks[u]
                    out_tracks[alias] = dataclasses.replace(t, name=alias, start_pose=f"{t.start_pose}~{v}",
                                                            end_pose=f"{t.end_pose}~{v}")
                names.append(alias)
            times = [t + (shift / fps if a.char == 2 else 0.0) for t in a.start_times]
            last = int(round(times[-1] * fps)) + out_tracks[names[-1]].frames
            ends.append(last)
            actors.append(PatchActor(char=a.char, units=names, start_times=times,
                                     start_pose=f"{a.start_pose}~{v}", end_pose=f"{a.end_pose}~{v}"))
        total = max(max(ends), int(round(base.duration * fps)) + 1)
        out.append(dataclasses.replace(
            base, name=f"{base.name}_s{k}", actors=(actors[0], actors[1]),
            r=float(base.r + rng.uniform(-0.1, 0.1)), theta1=float(base.theta1 + rng.uniform(-0.2, 0.2)),
            theta2=float(base.theta2 + rng.uniform(-0.2, 0.2)), duration=(total - 1) / fps))
    g = patch_geometry(out, out_tracks)
    start, end = configs_from_roots(g)
    for p, s, e in zip(out, start, end, strict=True):
        p.start_config, p.end_config = s, e
    return out, out_tracks
