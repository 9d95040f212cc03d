"""Actions: action units, standard poses and the action-level motion graph."""

from .library import MotionLibrary
from .unit import ActionUnit, LaunchParams, StandardPose, label_kind

__all__ = ["ActionUnit", "LaunchParams", "MotionLibrary", "StandardPose", "label_kind"]
