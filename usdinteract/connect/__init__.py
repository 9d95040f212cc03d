"""Connectivity: temporal and spatial connectability of interaction patches.

Pure computation on in-memory libraries and patches; reading and writing the
library stage is ``usdinteract.usd.connectivity_io`` (``api.connect`` does both).
"""

from __future__ import annotations

from .analyze import analyze
from .build import build_connectivity
from .table import NEWCOMER, SPATIAL, TEMPORAL, ConnectivityTable

__all__ = ["NEWCOMER", "SPATIAL", "TEMPORAL", "ConnectivityTable", "analyze", "build_connectivity"]
