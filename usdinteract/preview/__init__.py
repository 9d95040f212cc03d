"""Preview graphics through OpenImageIO: capsule characters, image sequences, GIFs, contact sheets."""

from __future__ import annotations

from ..palette import character_colors
from .camera import Camera, shot_cameras
from .render import render_frame
from .scene import SceneTracks, read_scene
from .sheets import contact_sheet, sheet_layout
from .shot import FrameStats, PatchKey, PreviewResult, library_sheets, patch_key_frame, render_preview

__all__ = [
    "Camera", "FrameStats", "PatchKey", "PreviewResult", "SceneTracks", "character_colors", "contact_sheet",
    "library_sheets", "patch_key_frame", "read_scene", "render_frame", "render_preview", "sheet_layout",
    "shot_cameras",
]
