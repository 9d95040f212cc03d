"""``info`` and ``check``: what a library, patches, connectivity or scene stage holds, and its validation."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..usd.scene_quality import SKATING_POSES
from .library import _library_findings, library_info


def info(path: str | Path, skating_poses: int | None = SKATING_POSES) -> dict[str, Any]:
    """What a library stage (with its patches and connectivity) or a composed scene stage holds; a scene's foot
    skating read through UsdSkel on about ``skating_poses`` poses, frame pairs spread over every character (None:
    every frame; see usd.scene_quality)."""
    from ..usd.library_io import read_library
    from ..usd.names import CHARACTERS
    from ..usd.stage import open_stage

    path = Path(path)
    stage = open_stage(path)
    if stage.GetPrimAtPath(CHARACTERS):
        return {**scene_info(stage, path, skating_poses), "hits": _hits_info(stage)}
    library = read_library(path)
    data = library_info(library)
    findings = _library_findings(library)
    if findings:
        data["warnings"] = findings
    data["patches"] = _patches_info(path)
    data["hits"] = _hits_info(stage) if data["patches"] else None
    data["connectivity"] = _connectivity_info(path)
    return data


def _hits_info(stage) -> dict[str, Any] | None:
    """Hit reactions and the share whose blow lands within HIT_REACH of the struck bones (None: no hits)."""
    from ..patches.strikes import HIT_REACH
    from ..usd.names import CHARACTERS
    from ..usd.strikes import landing_share, patch_strikes, scene_strikes

    strikes = scene_strikes(stage) if stage.GetPrimAtPath(CHARACTERS) else patch_strikes(stage)
    if not strikes:
        return None
    worst = max(strikes, key=lambda s: s.distance)
    return {"count": len(strikes), "landing": sum(s.lands for s in strikes), "share": landing_share(strikes),
            "within_m": HIT_REACH, "worst": {"where": worst.where, "attack": worst.attack,
                                                 "reaction": worst.reaction, "distance_m": worst.distance}}


def _patches_info(path: Path) -> dict[str, Any] | None:
    from ..usd.patches_io import read_patches

    found = read_patches(path)
    if not found:
        return None
    by_pattern: dict[str, int] = {}
    by_characters: dict[int, int] = {}
    for p in found:
        by_pattern[p.pattern] = by_pattern.get(p.pattern, 0) + 1
        by_characters[p.characters] = by_characters.get(p.characters, 0) + 1
    return {"count": len(found), "by_pattern": by_pattern, "by_characters": dict(sorted(by_characters.items()))}


def _connectivity_info(path: Path) -> dict[str, Any] | None:
    from pxr import Usd

    from ..connect import analyze
    from ..usd.connectivity_io import read_connectivity
    from ..usd.names import CONNECTIVITY

    stage = Usd.Stage.Open(str(path))
    if not stage.GetPrimAtPath(CONNECTIVITY):
        return None
    return analyze(read_connectivity(path))


def _skating_info(stage, poses: int | None) -> dict[str, Any] | None:
    """Foot skating of the scene against its library's own clips (usd.scene_quality; None without a library)."""
    from ..usd.scene_quality import scene_skating

    m = scene_skating(stage, poses)
    return None if m is None else {"scene": m.scene_share, "library": m.library_share, "ratio": m.ratio,
                                   "scene_frames": list(m.scene), "library_frames": list(m.library),
                                   "characters": m.characters, "poses_read": m.poses, "poses": m.of}


def scene_info(stage, path: Path, skating_poses: int | None = SKATING_POSES) -> dict[str, Any]:
    """Characters, frame range, events by join kind, patch and character count, the share of character-time in events, distinct
    opponents per character, arrivals, departures and eliminations."""
    from ..usd.scene_io import read_scene_timeline

    scene = read_scene_timeline(path)
    by_join: dict[str, int] = {}
    by_patch: dict[str, int] = {}
    by_chars: dict[int, int] = {}
    for e in scene.events:
        by_join[e.join] = by_join.get(e.join, 0) + 1
        by_patch[e.patch] = by_patch.get(e.patch, 0) + 1
        by_chars[len(e.characters)] = by_chars.get(len(e.characters), 0) + 1
    return {
        "kind": "scene", "file": str(path), "fps": scene.fps,
        "start": stage.GetStartTimeCode(), "end": stage.GetEndTimeCode(), "frames": scene.frames,
        "characters": len(scene.characters), "events": len(scene.events),
        "events_by_join": by_join, "events_by_characters": dict(sorted(by_chars.items())),
        "patches_used": len(by_patch),
        "events_by_patch": dict(sorted(by_patch.items(), key=lambda kv: (-kv[1], kv[0]))),
        "interaction_share": scene.interaction_share(),
        "skating": _skating_info(stage, skating_poses),
        **_crowd_info(scene),
        "layers": [lay.identifier for lay in stage.GetLayerStack(includeSessionLayers=False)],
    }


def _crowd_info(scene) -> dict[str, Any]:
    """Distinct opponents per character, arrivals, departures and eliminations (times in seconds)."""
    opponents = {name: len(v) for name, v in scene.opponents().items()}
    fought = [n for n in opponents.values() if n]
    moves = scene.comings_and_goings()

    def seconds(frame: int | None) -> float | None:
        return None if frame is None else round(frame / scene.fps, 4)

    return {
        "opponents_per_character": opponents,
        "distinct_opponents_mean": sum(fought) / max(len(fought), 1),
        "arrivals": {n: seconds(f) for n, f in moves["arrivals"].items()},
        "departures": {n: seconds(f) for n, f in moves["departures"].items()},
        "eliminations": {n: {"down": seconds(v["down"]), "removed": seconds(v["removed"])}
                         for n, v in moves["eliminations"].items()},
    }


def check(path: str | Path) -> list:
    """USD's validators plus the project's invariants; returns the issues found (``Issue``: severity,
    validator, message, site; ``is_error``)."""
    from ..usd.validate import check_stage

    return check_stage(Path(path))


def format_issues(issues: Sequence) -> str:
    """The issues :func:`check` found, one per line, with a summary line (``no issues`` when empty)."""
    from ..usd.validate import format_issues as _format

    return _format(list(issues))
