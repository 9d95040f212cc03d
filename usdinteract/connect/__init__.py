"""Connectivity: temporal and spatial connectability of interaction patches."""

from __future__ import annotations

from pathlib import Path

from .analyze import analyze
from .build import build_connectivity
from .table import NEWCOMER, SPATIAL, TEMPORAL, ConnectivityTable


def connect(root_path: str | Path, r_tolerance: float = 0.15, angle_tolerance_deg: float = 15.0,
            progress: bool = True) -> ConnectivityTable:
    """Read a library stage's library and patches, build the table, write its connectivity layer."""
    from ..errors import UsdInteractError
    from ..usd.connectivity_io import write_connectivity
    from ..usd.library_io import read_library
    from ..usd.patches_io import read_patches

    library = read_library(root_path)
    patches = read_patches(root_path)
    if not patches:
        raise UsdInteractError("library has no interaction patches (run `usdinteract patches build`)",
                               where=root_path)
    table = build_connectivity(library, patches, r_tolerance=r_tolerance, angle_tolerance_deg=angle_tolerance_deg,
                               progress=progress)
    write_connectivity(root_path, table)
    return table


__all__ = ["NEWCOMER", "SPATIAL", "TEMPORAL", "ConnectivityTable", "analyze", "build_connectivity", "connect"]
