"""MotionLibrary: clips, action units and standard poses, and the action graph over them."""

from __future__ import annotations

from dataclasses import dataclass, field

import networkx as nx

from ..motion.clip import MotionClip
from .unit import ActionUnit, StandardPose


@dataclass
class MotionLibrary:
    """Everything the later stages read: source clips, units, standard poses.

    ``clips`` maps clip name to MotionClip (all at ``fps``); units reference
    clips by name and standard poses by name. ``synthesized`` maps each unit
    that graph completion made (actions.complete) to the units it was made from.
    """

    clips: dict[str, MotionClip]
    units: list[ActionUnit]
    poses: dict[str, StandardPose] = field(default_factory=dict)
    fps: float = 30.0
    name: str = "Library"
    synthesized: dict[str, list[str]] = field(default_factory=dict)

    def unit(self, name: str) -> ActionUnit:
        for u in self.units:
            if u.name == name:
                return u
        raise KeyError(f"no action unit {name!r}")

    def labels(self) -> list[str]:
        return sorted({u.label for u in self.units})

    def units_by_label(self) -> dict[str, list[ActionUnit]]:
        out: dict[str, list[ActionUnit]] = {}
        for u in self.units:
            out.setdefault(u.label, []).append(u)
        return dict(sorted(out.items()))

    def unit_motion(self, unit: ActionUnit) -> MotionClip:
        """The unit's frames as a clip of their own."""
        return self.clips[unit.clip].slice(unit.start, unit.end + 1, name=unit.name)

    def graph(self) -> nx.MultiDiGraph:
        """The action-level motion graph: standard poses are nodes, units edges (key = unit name)."""
        g = nx.MultiDiGraph(name=self.name)
        for name in self.poses:
            g.add_node(name)
        for u in self.units:
            g.add_edge(u.start_pose, u.end_pose, key=u.name, label=u.label, unit=u.name)
        return g
