"""The Python API: the same verbs as the CLI (``library build``, ``info``, ``check``, ``patches build/export``,
``connect``, ``compose``, ``retarget``, ``preview``, ``package``, ``demo``).

One module per verb group, in the data's order: ``library``, ``patches`` (patches and connectivity),
``scene`` (compose), ``assets`` (retarget, compose --character), ``inspection`` (info, check), ``outputs``
(preview, package), ``builtin_demo`` (demo).
"""

from .assets import RetargetResult, parse_height_range, retarget
from .builtin_demo import EXAMPLES, demo
from .inspection import SKATING_POSES, check, format_issues, info, scene_info
from .library import build_library, library_info, library_outputs, require_library_valid
from .outputs import PREVIEW_FILES, package, preview
from .patches import build_patches, connect, export_patch
from .scene import (
    MIN_ARENA_SIDE,
    SCENE_BYTES_PER_CHARACTER_SECOND,
    ComposeResult,
    compose,
    parse_preferences,
)

__all__ = [
    "EXAMPLES", "MIN_ARENA_SIDE", "PREVIEW_FILES", "SCENE_BYTES_PER_CHARACTER_SECOND", "ComposeResult",
    "RetargetResult", "SKATING_POSES", "build_library", "build_patches", "check", "compose", "connect", "demo", "export_patch",
    "format_issues", "info", "library_info", "library_outputs", "package", "parse_height_range",
    "parse_preferences", "preview", "require_library_valid", "retarget", "scene_info",
]
