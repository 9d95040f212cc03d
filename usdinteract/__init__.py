"""usdinteract: multi-character interaction scenes from single-character mocap, as USD.

Importing the package registers the codeless USD schema, so the prim types
(UsdInteractActionUnit, ...) are known to every stage opened afterwards.
"""

from __future__ import annotations

# Must run before anything builds USD's schema registry.
from .usd.schema import register_schema as _register_schema

_register_schema()

__version__ = "0.1.0"

from .actions import ActionUnit, MotionLibrary, StandardPose  # noqa: E402
from .errors import UsdInteractError  # noqa: E402
from .motion import MotionClip, Skeleton  # noqa: E402

__all__ = ["ActionUnit", "MotionClip", "MotionLibrary", "Skeleton", "StandardPose", "UsdInteractError", "__version__"]
