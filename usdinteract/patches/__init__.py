"""Interaction patches: PatternLists -> search tree x initial conditions -> constraints -> best patches."""

from .generate import generate_patches
from .patch import InteractionPatch, PatchActor
from .patterns import Pattern, PatternError, read_patterns
from .search import search_pattern

__all__ = ["InteractionPatch", "PatchActor", "Pattern", "PatternError", "generate_patches",
           "read_patterns", "search_pattern"]
