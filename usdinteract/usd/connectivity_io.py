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

from ..connect.table import NO_CHARACTER, ConnectivityTable
from ..errors import SchemaError
from . import names as N
from . import schema as S
from .library_io import open_library_stage, replace_sublayer
from .patches_io import patch_prims
from .stage import attr, define_prim, object_name, rel, set_layer_metadata, unique_names

VT = Sdf.ValueTypeNames
CONNECTIVITY = N.CONNECTIVITY  # the table prim, re-exported beside read_connectivity

# attribute name -> (table field, Sdf type, Vt array type, numpy dtype, row width)
COLUMNS = {
    N.ENTRY_KIND: ("kind", VT.UCharArray, Vt.UCharArray, np.uint8, 1),
    N.ENTRY_SOURCE: ("source", VT.IntArray, Vt.IntArray, np.int32, 1),
    N.ENTRY_TARGET: ("target", VT.IntArray, Vt.IntArray, np.int32, 1),
    N.ENTRY_CASE: ("case", VT.UCharArray, Vt.UCharArray, np.uint8, 1),
    N.CHARACTER_MAP: ("character_map", VT.Int2Array, Vt.Vec2iArray, np.int32, 2),
    N.TIME_OFFSET: ("time_offset", VT.FloatArray, Vt.FloatArray, np.float32, 1),
    N.PLACEMENT: ("placement", VT.Float3Array, Vt.Vec3fArray, np.float32, 3),
}


def _patch_paths(stage: Usd.Stage | None, names: list[str]) -> list[str]:
    """Prim path of each patch name: as authored in the stage, else as the patches writer names them."""
    found = {object_name(p): str(p.GetPath()) for p in patch_prims(stage)} if stage is not None else {}
    default = [f"{N.PATCHES}/{n}" for n in unique_names(names)]
    return [found.get(n, d) for n, d in zip(names, default, strict=True)]


FINGERPRINT = "usdinteractPatchesFingerprint"
"""customLayerData key of the connectivity layer: the fingerprint of the patches layer it was built from."""


def patches_fingerprint(stage: Usd.Stage) -> str | None:
    """sha256 of the (strongest) layer holding ``/Library/Patches``: names, units, configurations; None if absent."""
    import hashlib

    for layer in stage.GetLayerStack(includeSessionLayers=False):
        if layer.GetPrimAtPath(N.PATCHES):
            return hashlib.sha256(layer.ExportToString().encode()).hexdigest()
    return None


def stale_reason(stage: Usd.Stage, prim: Usd.Prim) -> str | None:
    """Why a ConnectivityTable prim no longer describes the stage's patches (None when it does)."""
    layer = next((lay for lay in stage.GetLayerStack(includeSessionLayers=False)
                  if lay.GetPrimAtPath(prim.GetPath())), None)
    recorded = layer.customLayerData.get(FINGERPRINT) if layer is not None else None
    r = prim.GetRelationship(N.TABLE_PATCHES)
    targets = [str(t) for t in (r.GetTargets() if r else [])]
    current = [str(p.GetPath()) for p in patch_prims(stage)]
    if targets != current:
        missing = sum(1 for t in targets if not stage.GetPrimAtPath(t))
        return (f"the connectivity table was built for {len(targets)} patches, the library now has {len(current)}"
                + (f" ({missing} it names are gone)" if missing else "")
                + "; run `usdinteract connect` to rebuild it")
    if recorded and recorded != patches_fingerprint(stage):
        return "the patches were rebuilt after the connectivity table; run `usdinteract connect` to rebuild it"
    return None


def build_connectivity_layer(table: ConnectivityTable, patch_paths: list[str], fps: float = 30.0,
                             fingerprint: str | None = None) -> Sdf.Layer:
    """The connectivity layer for ``table`` whose ``patches`` rel targets ``patch_paths``; ``fingerprint``
    (:func:`patches_fingerprint`) records which patches it was built from."""
    layer = Sdf.Layer.CreateAnonymous(".usda")
    set_layer_metadata(layer, fps, default_prim=N.LIBRARY_PRIM, doc="usdinteract library: connectivity table")
    if fingerprint:
        layer.customLayerData = {FINGERPRINT: fingerprint}
    with Sdf.ChangeBlock():
        define_prim(layer, N.LIBRARY, "Scope")
        spec = define_prim(layer, N.CONNECTIVITY, S.CONNECTIVITY_TABLE)
        rel(spec, N.TABLE_PATCHES, patch_paths)
        for name, (field, sdf_type, vt_type, dtype, width) in COLUMNS.items():
            a = np.ascontiguousarray(getattr(table, field), dtype=dtype)
            if name == N.CHARACTER_MAP:
                a = _author_wide_map(spec, a)
            a = a.reshape(-1, width) if width > 1 else a.reshape(-1)
            attr(spec, name, sdf_type, vt_type.FromNumpy(a))
        attr(spec, N.R_TOLERANCE, VT.Float, float(table.r_tolerance))
        attr(spec, N.ANGLE_TOLERANCE, VT.Float, float(table.angle_tolerance))
    return layer


def _author_wide_map(spec: Sdf.PrimSpec, cmap: np.ndarray) -> np.ndarray:
    """Author B's characters 3 and 4 of a wider character map as ``characterMap34``; the first two columns."""
    cmap = cmap.reshape(len(cmap), -1)
    if cmap.shape[1] > 2:
        wide = np.full((len(cmap), 2), NO_CHARACTER, np.int32)
        wide[:, :cmap.shape[1] - 2] = cmap[:, 2:4]
        attr(spec, N.CHARACTER_MAP_34, VT.Int2Array, Vt.Vec2iArray.FromNumpy(np.ascontiguousarray(wide)))
    return np.ascontiguousarray(cmap[:, :2])


def write_connectivity(root_path: str | Path, table: ConnectivityTable) -> Path:
    """Write ``LIB_connectivity.usdc`` (replacing only that layer); returns its path."""
    root = Path(root_path)
    stage = open_library_stage(root)
    paths = _patch_paths(stage, list(table.patches))
    fps = stage.GetTimeCodesPerSecond()
    fingerprint = patches_fingerprint(stage)
    del stage
    return replace_sublayer(root, "connectivity", build_connectivity_layer(table, paths, fps, fingerprint))


def table_from_prim(stage: Usd.Stage, prim: Usd.Prim, where: str) -> ConnectivityTable:
    """A ConnectivityTable prim's arrays (patch names from the targeted prims)."""
    path = str(prim.GetPath())
    names = []
    r = prim.GetRelationship(N.TABLE_PATCHES)
    for t in (r.GetTargets() if r else []):
        p = stage.GetPrimAtPath(t)
        names.append(object_name(p) if p else t.name)
    cols = {}
    for name, (field, _sdf, _vt, dtype, width) in COLUMNS.items():
        a = prim.GetAttribute(name)
        v = a.Get() if a and a.HasAuthoredValue() else None
        arr = np.zeros((0, width) if width > 1 else 0, dtype) if v is None else np.asarray(v, dtype=dtype)
        cols[field] = arr.reshape(-1, width) if width > 1 else arr.reshape(-1)
    a = prim.GetAttribute(N.CHARACTER_MAP_34)
    if a and a.HasAuthoredValue():
        wide = np.asarray(a.Get(), np.int32).reshape(-1, 2)
        if len(wide) != len(cols["character_map"]):
            raise SchemaError(f"{N.CHARACTER_MAP_34} has {len(wide)} entries, {N.CHARACTER_MAP} "
                              f"{len(cols['character_map'])}", where=where, prim=path)
        cols["character_map"] = np.concatenate([cols["character_map"], wide], axis=1)
    n = {len(v) for v in cols.values()}
    if len(n) != 1:
        raise SchemaError(f"entry arrays differ in length ({', '.join(f'{k}={len(v)}' for k, v in cols.items())})",
                          where=where, prim=path)

    def scalar(name: str, default: float) -> float:
        a = prim.GetAttribute(name)
        v = a.Get() if a else None
        return float(default if v is None else v)

    return ConnectivityTable(patches=names, r_tolerance=scalar(N.R_TOLERANCE, 0.15),
                             angle_tolerance=scalar(N.ANGLE_TOLERANCE, float(np.radians(15.0))), **cols)


def read_connectivity(root_path: str | Path) -> ConnectivityTable:
    """The library's connectivity table."""
    where = str(root_path)
    stage = open_library_stage(root_path)
    prim = stage.GetPrimAtPath(N.CONNECTIVITY)
    if not prim:
        raise SchemaError("library has no connectivity table (run `usdinteract connect`)", where=where,
                          prim=N.CONNECTIVITY)
    if prim.GetTypeName() != S.CONNECTIVITY_TABLE:
        raise SchemaError(f"prim is {prim.GetTypeName() or 'untyped'}, expected {S.CONNECTIVITY_TABLE}",
                          where=where, prim=N.CONNECTIVITY)
    return table_from_prim(stage, prim, where)


def read_current_connectivity(root_path: str | Path) -> ConnectivityTable:
    """The library's connectivity table, refused (one-line SchemaError) when its patches were rebuilt since."""
    table = read_connectivity(root_path)
    stage = open_library_stage(root_path)
    why = stale_reason(stage, stage.GetPrimAtPath(N.CONNECTIVITY))
    if why:
        raise SchemaError(why, where=str(root_path), prim=N.CONNECTIVITY)
    return table
