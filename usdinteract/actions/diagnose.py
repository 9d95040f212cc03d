"""Why a library cannot compose: findings about its action graph, for ``info`` and ``check``.

A composed character walks the action graph: where the graph is not
strongly connected a character that enters a pose may never leave it, a pose
without locomotion cannot approach a partner, and a pattern whose actions the
library lacks yields no patches. Each finding says what ``compose`` will do.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import networkx as nx
import numpy as np

from .complete import joint_speeds, source_speed_range
from .library import MotionLibrary
from .poses import pose_joints
from .skating import library_skating
from .unit import LOCOMOTION_LABELS

SPEED_TOLERANCE = 1.0 + 1e-6  # of the source's fastest joint speed
SKATING_RATIO = 1.1           # synthesised units may skate this much more often than the source


@dataclass(frozen=True)
class Finding:
    """One diagnosis: ``severity`` "warning" or "error", a short ``code`` and the message."""

    severity: str
    code: str
    message: str


def graph_findings(library: MotionLibrary) -> list[Finding]:
    """Disconnected graph, poses without locomotion, attacks without any reaction."""
    out: list[Finding] = []
    g = library.graph()
    comps = [sorted(c) for c in nx.strongly_connected_components(g)]
    if len(comps) > 1:
        groups = "; ".join(", ".join(c) for c in sorted(comps))
        out.append(Finding("warning", "DisconnectedGraph",
                           f"the action graph has {len(comps)} strongly connected components ({groups}): a "
                           "character that enters one cannot reach the others, so compose keeps it there and "
                           "drops interactions that start elsewhere (library build synthesises transitions "
                           "unless --no-complete)"))
    walking = {u.start_pose for u in library.units if u.label in LOCOMOTION_LABELS and u.start_pose == u.end_pose}
    used = {u.start_pose for u in library.units if u.kind in ("attack", "reaction")}
    still = sorted(used - walking)
    if still:
        out.append(Finding("warning", "NoLocomotion",
                           f"poses {', '.join(still)} start attacks or reactions but have no locomotion: a "
                           "character there cannot approach a partner, so compose places interactions only where "
                           "it already stands"))
    kinds = {u.kind for u in library.units}
    if "attack" in kinds and "reaction" not in kinds:
        out.append(Finding("warning", "NoReactions",
                           "the library has attacks but no reactions (hit_head, hit_body, knockdown, avoid, ...): "
                           "patterns pairing an attack with a reaction cannot be read against it, so compose "
                           "plays only the patterns whose actions it has (an attack against step_back, say)"))
    return out


def synthesized_findings(library: MotionLibrary) -> list[Finding]:
    """Synthesised units whose body joints move faster than any source clip moves them (errors)."""
    out: list[Finding] = []
    limits: dict[int, np.ndarray] = {}
    for name in library.synthesized:
        try:
            unit = library.unit(name)
        except KeyError:
            continue
        clip = library.clips[unit.clip]
        key = id(clip.skeleton)
        if key not in limits:
            limits[key] = source_speed_range(library, clip.skeleton)
        speed = joint_speeds(library.unit_motion(unit))
        # a ground-level root above the hips carries no body (poses.pose_joints)
        body = np.zeros(len(speed), bool)
        body[pose_joints(clip.skeleton)] = True
        over = body & (speed > limits[key] * SPEED_TOLERANCE)
        if np.any(over):
            j = int(np.argmax(np.where(over, speed / np.maximum(limits[key], 1e-9), 0)))
            out.append(Finding("error", "SynthesizedSpeed",
                               f"synthesised unit {name!r}: joint {clip.skeleton.joint_names[j]!r} moves at "
                               f"{speed[j]:.2f} m/s, faster than the source's {limits[key][j]:.2f} m/s"))
    return out


def skating_findings(library: MotionLibrary) -> list[Finding]:
    """Synthesised units whose feet slide more often than the source clips' (actions.skating)."""
    if not library.synthesized:
        return []
    src, syn = library_skating(library), library_skating(library, synthesized=True)
    if syn <= SKATING_RATIO * src:
        return []
    return [Finding("warning", "SynthesizedSkating",
                    f"feet slide in {syn:.1%} of the synthesised units' ground-contact frames against {src:.1%} "
                    "in the source clips: composed scenes that use them skate more than the library")]


def pattern_findings(library: MotionLibrary, patterns: Iterable) -> list[Finding]:
    """Patterns (``Pattern`` objects) whose actions the library has no unit for."""
    have = set(library.labels())
    out = []
    for p in patterns:
        missing = sorted({label for _, label in p.entries} - have)
        if missing:
            out.append(Finding("warning", "MissingActions",
                               f"pattern {p.name!r} needs {', '.join(missing)}, which the library lacks: it "
                               "yields no patches and compose never plays it"))
    return out


def library_findings(library: MotionLibrary, patterns: Iterable | None = None) -> list[Finding]:
    """Every finding about ``library`` (and ``patterns`` when given)."""
    out = graph_findings(library) + synthesized_findings(library) + skating_findings(library)
    if patterns is not None:
        out += pattern_findings(library, patterns)
    return out
