"""Summary of a connectivity table as a graph (networkx): counts, dead ends, strongly connected core."""

from __future__ import annotations

from typing import Any

import networkx as nx
import numpy as np

from .table import SPATIAL, TEMPORAL, ConnectivityTable

KIND_NAMES = {TEMPORAL: "temporal", SPATIAL: "spatial"}


def temporal_graph(table: ConnectivityTable) -> nx.DiGraph:
    """Patches as nodes (by index), one edge per (source, target) with a temporal entry."""
    g = nx.DiGraph()
    g.add_nodes_from(range(len(table.patches)))
    m = table.kind == TEMPORAL
    g.add_edges_from(zip(table.source[m].tolist(), table.target[m].tolist(), strict=True))
    return g


def analyze(table: ConnectivityTable) -> dict[str, Any]:
    """Entries by kind and by (kind, case); temporal dead ends; the largest temporal SCC."""
    by_kind = {KIND_NAMES.get(int(k), str(int(k))): int(np.sum(table.kind == k)) for k in (TEMPORAL, SPATIAL)}
    by_case = {}
    for k in (TEMPORAL, SPATIAL):
        m = table.kind == k
        counts = np.bincount(table.case[m], minlength=6 if k == TEMPORAL else 5)
        by_case[KIND_NAMES[k]] = {int(c): int(n) for c, n in enumerate(counts)}
    g = temporal_graph(table)
    dead = sorted(n for n in g.nodes if g.out_degree(n) == 0)
    sccs = sorted(nx.strongly_connected_components(g), key=lambda c: (-len(c), min(c))) if len(g) else []
    largest = sorted(sccs[0]) if sccs else []
    return {
        "patches": len(table.patches),
        "entries": len(table),
        "by_kind": by_kind,
        "by_case": by_case,
        "dead_ends": [table.patches[i] for i in dead],
        "largest_scc_size": len(largest),
        "largest_scc": [table.patches[i] for i in largest],
        "scc_count": len(sccs),
    }
