"""The usdinteract schema's prim paths and property names: the one place they are spelled.

Writers, readers, the validator and the preview all import these, so a
renamed attribute or moved scope changes in one line. Values are the names
authored in the files (``schemas/schema.usda`` declares the typed ones).
"""

from __future__ import annotations

# Namespace of the custom (non-schema) properties.
NS = "usdinteract:"

# --- library stage paths -------------------------------------------------------
LIBRARY = "/Library"
ACTIONS = f"{LIBRARY}/Actions"
MOTION = f"{LIBRARY}/Motion"
PATCHES = f"{LIBRARY}/Patches"
CONNECTIVITY = f"{LIBRARY}/Connectivity"

# --- scene stage paths ---------------------------------------------------------
SCENE = "/Scene"
CHARACTERS = "/Scene/Characters"
ANIMATIONS = "/Scene/Animations"
EVENTS = "/Scene/Events"
LIBRARY_REF = "/Scene/Library"
UNITS = "/Units"
ASSET_PREFIX = "CharacterAsset_"
