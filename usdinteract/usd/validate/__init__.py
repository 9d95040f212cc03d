"""``usdinteract check``: USD's own validators plus the project's invariants, as UsdValidation validators.

usd-core 26.11 accepts validators registered from Python
(``ValidationRegistry().RegisterStageValidator(metadata, fn)``, no plugin
needed), so the method invariants run inside the same ``ValidationContext``
as USD's validators (what usdchecker runs) and any UsdValidation client sees
them too. They are registered on first use under ``usdInteractValidators:*``.

One module per rule set: ``library`` (layer metadata, schema types, library,
patches), ``connectivity``, ``scene``, ``quality`` (hits that land, skating);
``registry`` registers them and runs the check; ``findings`` is what they report.
"""

from .connectivity import CONNECTIVITY, connectivity_errors, connectivity_table_errors
from .findings import KEYWORD, PREFIX, Issue, format_issues, has_errors
from .library import (
                      LAYER_METADATA,
                      LIBRARY,
                      LIBRARY_GRAPH,
                      PATCHES,
                      SCHEMA_TYPES,
                      layer_metadata_errors,
                      library_errors,
                      library_graph_errors,
                      patch_errors,
                      schema_type_errors,
)
from .quality import SKATING, STRIKES, skating_errors, strike_errors
from .registry import all_validators, check_stage, register_validators
from .scene import SCENE, scene_errors

__all__ = [
    "CONNECTIVITY", "KEYWORD", "LAYER_METADATA", "LIBRARY", "LIBRARY_GRAPH", "PATCHES", "PREFIX", "SCENE",
    "SCHEMA_TYPES", "SKATING", "STRIKES", "Issue", "all_validators", "check_stage", "connectivity_errors",
    "connectivity_table_errors", "format_issues", "has_errors", "layer_metadata_errors", "library_errors",
    "library_graph_errors", "patch_errors", "register_validators", "scene_errors", "schema_type_errors",
    "skating_errors", "strike_errors",
]
