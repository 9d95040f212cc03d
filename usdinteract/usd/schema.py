"""Registration of the codeless usdinteract schema shipped in ``schemas/``."""

from __future__ import annotations

from pathlib import Path

from pxr import Plug, Usd

# Prim type names, as declared in schemas/schema.usda.
ACTION_GRAPH = "UsdInteractActionGraph"
STANDARD_POSE = "UsdInteractStandardPose"
ACTION_UNIT = "UsdInteractActionUnit"
INTERACTION_PATCH = "UsdInteractInteractionPatch"
PATCH_ACTOR = "UsdInteractPatchActor"
CONNECTIVITY_TABLE = "UsdInteractConnectivityTable"
INTERACTION_EVENT = "UsdInteractInteractionEvent"
PRIM_TYPES = (
    ACTION_GRAPH, STANDARD_POSE, ACTION_UNIT, INTERACTION_PATCH,
    PATCH_ACTOR, CONNECTIVITY_TABLE, INTERACTION_EVENT,
)


def schema_dir() -> Path:
    """Folder holding plugInfo.json and generatedSchema.usda.

    Installed, it is the ``usdinteract.schemas`` package (mapped from the
    top-level ``schemas/``); in a source tree it is ``schemas/`` itself.
    """
    try:
        from .. import schemas  # type: ignore[attr-defined]

        return Path(schemas.__file__).parent
    except ImportError:
        return Path(__file__).resolve().parents[2] / "schemas"


def register_schema() -> None:
    """Register the plugin; a no-op when it is already registered."""
    if Plug.Registry().GetPluginWithName("usdInteract") is None:
        Plug.Registry().RegisterPlugins(str(schema_dir()))


def schema_registered() -> bool:
    """True when USD knows the prim types (the registry was built after registration)."""
    return Usd.SchemaRegistry().FindConcretePrimDefinition(ACTION_UNIT) is not None


def fallback_prim_types() -> dict[str, list[str]]:
    """The schema's fallbackPrimTypes, to author in root layers for tools without the plugin."""
    return {t: ["Scope"] for t in PRIM_TYPES}
