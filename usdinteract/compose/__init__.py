"""Composer: grow a scene of many interacting characters from connectable patches.

The rooms: :mod:`.settings` (every tunable), :mod:`.prepared` (patches and
table rows precomputed), :mod:`.timelines` (committed per-frame futures and
collision queries), :mod:`.candidates` (generation and Eq. 1 ranking),
:mod:`.movers` and :mod:`.locomotion` (walking, getting up), :mod:`.strategy`
(crowd or hero mode) and :mod:`.composer` (the event loop). The scene data
model is :mod:`.scene`.

The composer's names load on first use, so that reading the scene data model
(as the USD writer does) does not import the composer.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

from .scene import Scene, SceneCharacter, SceneEvent, Segment

if TYPE_CHECKING:
    from .candidate_data import Candidate
    from .composer import Composer, compose, default_arena
    from .scene_points import segment_points
    from .settings import DEFAULT_SETTINGS, ComposerSettings, HeroSettings
    from .strategy import CrowdStrategy, HeroStrategy

_LAZY = {"Composer": "composer", "compose": "composer", "default_arena": "settings", "segment_points": "scene_points",
         "ComposerSettings": "settings", "HeroSettings": "settings", "DEFAULT_SETTINGS": "settings",
         "Candidate": "candidates", "CrowdStrategy": "strategy", "HeroStrategy": "strategy"}

__all__ = ["DEFAULT_SETTINGS", "Candidate", "Composer", "ComposerSettings", "CrowdStrategy", "HeroSettings",
           "HeroStrategy", "Scene", "SceneCharacter", "SceneEvent", "Segment", "compose", "default_arena",
           "segment_points"]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
