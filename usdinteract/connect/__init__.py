"""Connectivity: temporal and spatial connectability of interaction patches."""

from .table import NEWCOMER, SPATIAL, TEMPORAL, ConnectivityTable

__all__ = ["NEWCOMER", "SPATIAL", "TEMPORAL", "ConnectivityTable"]
