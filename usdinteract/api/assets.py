"""``retarget`` and ``compose --character``: composed characters rebound onto studio UsdSkel character assets."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import UsdInteractError


# --- retargeting onto character assets ------------------------------------------------------
@dataclass
class RetargetResult:
    """What :func:`retarget` (or ``compose(character=...)``) made: the writer's report, the per-character
    retarget (motions, strike contacts, sizes) and the characters' asset and height choices."""

    report: Any
    retargeted: Any
    assignment: Any
    heights: Any


def parse_height_range(value: str | Sequence[float] | None) -> tuple[float, float] | None:
    """``"0.92,1.08"`` or (0.92, 1.08) -> a checked (low, high) height factor range; None stays None."""
    if value is None:
        return None
    try:
        parts = [float(v) for v in (value.split(",") if isinstance(value, str) else value)]
    except (TypeError, ValueError):
        raise UsdInteractError(f"--height-range needs two numbers LOW,HIGH, got {value!r}") from None
    if len(parts) != 2 or not all(math.isfinite(v) for v in parts) or not 0.0 < parts[0] <= parts[1] <= 10.0:
        raise UsdInteractError(f"--height-range needs two numbers 0 < LOW <= HIGH (e.g. 0.92,1.08), got {value!r}")
    return parts[0], parts[1]


def _read_assets(character: Sequence[str] | str, roles: str | Path | None):
    from ..usd.character_assets import read_characters

    specs = [character] if isinstance(character, str) else list(character)
    if not specs:
        raise UsdInteractError("--character: give at least one ASSET.usd[:/Prim][=WEIGHT]")
    return read_characters(specs, roles)


def _cast(library, assets, characters: int, seed: int, height_range):
    """(assignment, heights, BodyScales) of the composer's ``characters`` (by scene index) for ``assets``."""
    from ..compose.spatial import BodyScales
    from ..retarget import character_heights, character_sizes, choose_assets

    assignment = choose_assets(characters, seed, [a.weight for a in assets])
    heights = character_heights(characters, seed, height_range)
    source = next(iter(library.clips.values())).skeleton
    size, legs, torso = character_sizes(source, [a.skeleton for a in assets], assignment, heights)
    return assignment, heights, BodyScales.of(size, legs, torso)


def _retarget_played(played, assets, output: Path, seed: int, height_range, strikes: bool = True, *,
                     reuse: bool = True, remove_stale: tuple[Path, ...] = (), cast=None, shifts=None,
                     where: Path | None = None, extra=None) -> RetargetResult:
    """Retarget a scene's playback (``played``: a :class:`usdinteract.usd.retarget_io.ScenePlayback`) onto
    ``assets`` and write it at ``output``: each asset's units shared by value clips with ``reuse``, else
    baked. ``cast`` (assignment, heights by scene index): what the composer sized each character for;
    ``extra`` (kind -> (path, layer)) saved in the same commit."""
    from ..retarget import character_heights, character_index, choose_assets
    from ..retarget.playback import retarget_playback
    from ..usd.retarget_io import write_retargeted_reused, write_retargeted_scene

    plan = played.plan
    n = len(plan.characters)
    assignment = choose_assets(n, seed, [a.weight for a in assets])
    heights = character_heights(n, seed, height_range)
    index = [character_index(c.name) for c in plan.characters] if cast is not None else []
    if cast is not None and all(i is not None and i < len(cast[0]) for i in index):
        # composed with the assets: each character wears what the composer sized it for
        assignment, heights = cast[0][index], cast[1][index]
    try:
        done = retarget_playback(plan, played.records, [a.skeleton for a in assets], assignment, heights,
                                 played.fps, played.attack_units, played.events, strikes=strikes, shifts=shifts)
    except UsdInteractError as err:
        raise UsdInteractError(err.message, where=where) from None
    write = write_retargeted_reused if reuse else write_retargeted_scene
    report = write(output, done, assets, played.fps, played.events_layer, played.seed, played.arena,
                   played.visibility, remove_stale=remove_stale, extra=extra)
    return RetargetResult(report, done, assignment, heights)


def retarget(
    scene: str | Path,
    output: str | Path,
    *,
    character: Sequence[str] | str,
    roles: str | Path | None = None,
    height_range: str | Sequence[float] | None = None,
    seed: int | None = None,
    strikes: bool = True,
) -> RetargetResult:
    """Rebind a composed scene's characters to character assets, in new layers at ``output``.

    ``character``: ``ASSET.usd[:/Prim][=WEIGHT]`` specs (weights share the
    crowd out), ``roles`` a role map for the assets' joints, ``height_range``
    (low, high) a uniform height factor per character, deterministic from
    ``seed`` (default the scene's). The original scene is left untouched: the
    new root sublayers its events layer by relative path and references the
    assets. ``strikes`` drives attacks onto the retargeted opponents (IK).
    A scene written with value clips and no ``height_range`` gets each
    asset's units retargeted once and shared by value clips; otherwise the
    animation is baked per character.
    """
    from ..atomic import refuse_overwrite, stage_files
    from ..usd.retarget_io import (
        read_scene_playback,
        read_scene_sources,
        retarget_layers,
        reused_layers,
        sources_playback,
    )

    scene, output = Path(scene), Path(output)
    if output.suffix != ".usda":
        raise UsdInteractError("the scene root layer must be a .usda file", where=output)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**31):
        raise UsdInteractError(f"--seed must be an integer in 0..{2**31 - 1}, got {seed!r}")
    hr = parse_height_range(height_range)
    if not scene.is_file():
        raise UsdInteractError("no such scene", where=scene)
    assets = _read_assets(character, roles)
    inputs = [*stage_files(scene), *(f for a in assets for f in stage_files(a.file))]
    refuse_overwrite(inputs, retarget_layers(output).values())
    # value clips: each asset's units retargeted once, every character sequencing its asset's clip; heights that
    # vary against the strides the scene was composed with would make a clip per character: baked instead
    played = read_scene_playback(scene) if hr is None else None
    if played is not None:
        refuse_overwrite(inputs, reused_layers(output).values())
        return _retarget_played(played, assets, output, played.seed or 0 if seed is None else seed, hr, strikes,
                                where=scene)
    played = sources_playback(read_scene_sources(scene))
    return _retarget_played(played, assets, output, played.seed or 0 if seed is None else seed, hr, strikes,
                            reuse=False, where=scene)
