"""The library's connectivity layer: ``/Library/Connectivity``, one UsdInteractConnectivityTable.

Entries are columnar arrays authored with ``Vt.*Array.FromNumpy`` (no
per-entry Python objects), so a million entries write and load in seconds;
``patches`` is an ordered relationship to the InteractionPatch prims the
patches writer authored (``/Library/Patches/<name>``), and the entries index
that order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, Vt

from ..connect.table import ConnectivityTable
from ..errors import SchemaError
from . import schema as S
from .library_io import LIBRARY, open_library_stage, replace_sublayer
from .stage import NS, attr, define_prim, rel, set_layer_metadata, unique_names

VT = Sdf.ValueTypeNames
CONNECTIVITY = f"{LIBRARY}/Connectivity"
PATCHES = f"{LIBRARY}/Patches"

# attribute name -> (table field, Sdf type, Vt array type, numpy dtype, row width)
COLUMNS = {
    "kind": ("kind", VT.UCharArray, Vt.UCharArray, np.uint8, 1),
    "source": ("source", VT.IntArray, Vt.IntArray, np.int32, 1),
    "target": ("target", VT.IntArray, Vt.IntArray, np.int32, 1),
    "case": ("case", VT.UCharArray, Vt.UCharArray, np.uint8, 1),
    "characterMap": ("character_map", VT.Int2Array, Vt.Vec2iArray, np.int32, 2),
    "timeOffset": ("time_offset", VT.FloatArray, Vt.FloatArray, np.float32, 1),
    "placement": ("placement", VT.Float3Array, Vt.Vec3fArray, np.float32, 3),
}


def _patch_paths(stage: Usd.Stage | None, names: list[str]) -> list[str]:
    """Prim path of each patch name: as authored in the stage, else as the patches writer names them."""
    found: dict[str, str] = {}
    if stage is not None:
        for prim in stage.Traverse():
            if prim.GetTypeName() == S.INTERACTION_PATCH:
                a = prim.GetAttribute(NS + "name")
                found[str(a.Get()) if a and a.HasAuthoredValue() else prim.GetName()] = str(prim.GetPath())
    default = [f"{PATCHES}/{n}" for n in unique_names(names)]
    return [found.get(n, d) for n, d in zip(names, default, strict=True)]


def build_connectivity_layer(table: ConnectivityTable, patch_paths: list[str], fps: float = 30.0) -> Sdf.Layer:
    """The connectivity layer for ``table`` whose ``patches`` rel targets ``patch_paths``."""
    layer = Sdf.Layer.CreateAnonymous(".usda")
    set_layer_metadata(layer, fps, default_prim="Library", doc="usdinteract library: connectivity table")
    with Sdf.ChangeBlock():
        define_prim(layer, LIBRARY, "Scope")
        spec = define_prim(layer, CONNECTIVITY, S.CONNECTIVITY_TABLE)
        rel(spec, "patches", patch_paths)
        for name, (field, sdf_type, vt_type, dtype, width) in COLUMNS.items():
            a = np.ascontiguousarray(getattr(table, field), dtype=dtype)
            a = a.reshape(-1, width) if width > 1 else a.reshape(-1)
            attr(spec, name, sdf_type, vt_type.FromNumpy(a))
        attr(spec, "rTolerance", VT.Float, float(table.r_tolerance))
        attr(spec, "angleTolerance", VT.Float, float(table.angle_tolerance))
    return layer


def write_connectivity(root_path: str | Path, table: ConnectivityTable) -> Path:
    """Write ``LIB_connectivity.usdc`` (replacing only that layer); returns its path."""
    root = Path(root_path)
    stage = open_library_stage(root)
    paths = _patch_paths(stage, list(table.patches))
    fps = stage.GetTimeCodesPerSecond()
    del stage
    return replace_sublayer(root, "connectivity", build_connectivity_layer(table, paths, fps))


def table_from_prim(stage: Usd.Stage, prim: Usd.Prim, where: str) -> ConnectivityTable:
    """A ConnectivityTable prim's arrays (patch names from the targeted prims)."""
    path = str(prim.GetPath())
    names = []
    r = prim.GetRelationship("patches")
    for t in (r.GetTargets() if r else []):
        p = stage.GetPrimAtPath(t)
        a = p.GetAttribute(NS + "name") if p else None
        names.append(str(a.Get()) if a and a.HasAuthoredValue() else t.name)
    cols = {}
    for name, (field, _sdf, _vt, dtype, width) in COLUMNS.items():
        a = prim.GetAttribute(name)
        v = a.Get() if a and a.HasAuthoredValue() else None
        arr = np.zeros((0, width) if width > 1 else 0, dtype) if v is None else np.asarray(v, dtype=dtype)
        cols[field] = arr.reshape(-1, width) if width > 1 else arr.reshape(-1)
    n = {len(v) for v in cols.values()}
    if len(n) != 1:
        raise SchemaError(f"entry arrays differ in length ({', '.join(f'{k}={len(v)}' for k, v in cols.items())})",
                          where=where, prim=path)

    def scalar(name: str, default: float) -> float:
        a = prim.GetAttribute(name)
        v = a.Get() if a else None
        return float(default if v is None else v)

    return ConnectivityTable(patches=names, r_tolerance=scalar("rTolerance", 0.15),
                             angle_tolerance=scalar("angleTolerance", float(np.radians(15.0))), **cols)


def read_connectivity(root_path: str | Path) -> ConnectivityTable:
    """The library's connectivity table."""
    where = str(root_path)
    stage = open_library_stage(root_path)
    prim = stage.GetPrimAtPath(CONNECTIVITY)
    if not prim:
        raise SchemaError("library has no connectivity table (run `usdinteract connect`)", where=where,
                          prim=CONNECTIVITY)
    if prim.GetTypeName() != S.CONNECTIVITY_TABLE:
        raise SchemaError(f"prim is {prim.GetTypeName() or 'untyped'}, expected {S.CONNECTIVITY_TABLE}",
                          where=where, prim=CONNECTIVITY)
    return table_from_prim(stage, prim, where)
