"""Composer: grow a scene of many interacting characters from connectable patches."""

from .scene import Scene, SceneCharacter, SceneEvent, Segment

__all__ = ["Scene", "SceneCharacter", "SceneEvent", "Segment"]
