"""Looks that survive the trip to other tools: a UsdPreviewSurface material per character colour, bound to a body.

Every consumer of UsdShade (Hydra Storm, Blender, Omniverse, Houdini) reads a
``UsdPreviewSurface``; its ``diffuseColor`` is the linear form of the preview
palette (:func:`usdinteract.palette.character_colors`), so a renderer shows
character ``i`` in the colour ``usdinteract preview`` gives it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pxr import Gf, Sdf

from ..palette import character_colors
from .stage import attr, define_prim, rel

VT = Sdf.ValueTypeNames

LOOKS = "Looks"  # the Scope holding a stage's materials, under its default prim
SURFACE = "PreviewSurface"  # the Shader of each material
ROUGHNESS = 0.55


def material_name(index: int) -> str:
    """The material of palette colour ``index``: ``Color_00``, ``Color_01``, ..."""
    return f"Color_{index:02d}"


def author_material(layer: Sdf.Layer, path: str, color_linear: Sequence[float]) -> Sdf.PrimSpec:
    """A Material at ``path`` whose surface is a UsdPreviewSurface of linear ``diffuseColor`` ``color_linear``."""
    mat = define_prim(layer, path, "Material")
    shader = define_prim(layer, f"{path}/{SURFACE}", "Shader")
    attr(shader, "info:id", VT.Token, "UsdPreviewSurface", uniform=True)
    attr(shader, "inputs:diffuseColor", VT.Color3f, Gf.Vec3f(*(float(c) for c in color_linear)))
    attr(shader, "inputs:roughness", VT.Float, ROUGHNESS)
    attr(shader, "inputs:metallic", VT.Float, 0.0)
    out = attr(shader, "outputs:surface", VT.Token)
    surface = attr(mat, "outputs:surface", VT.Token)
    surface.connectionPathList.explicitItems = [out.path]
    return mat


def author_palette(layer: Sdf.Layer, scope: str, count: int) -> list[str]:
    """Materials for the first ``count`` palette colours under the Scope ``scope``; their paths, in colour order."""
    define_prim(layer, scope, "Scope")
    colors = character_colors(max(count, 0), linear=True)
    paths = [f"{scope}/{material_name(i)}" for i in range(count)]
    for path, c in zip(paths, np.asarray(colors), strict=True):
        author_material(layer, path, c)
    return paths


def bind_material(spec: Sdf.PrimSpec, material: str) -> None:
    """Bind ``material`` to the prim ``spec`` (MaterialBindingAPI applied, ``material:binding`` authored)."""
    apply_api(spec, "MaterialBindingAPI")
    rel(spec, "material:binding", [material])


def apply_api(spec: Sdf.PrimSpec, api: str) -> None:
    """Prepend the applied API schema ``api`` to ``spec``'s apiSchemas (kept once, in order)."""
    current = spec.GetInfo("apiSchemas") if spec.HasInfo("apiSchemas") else Sdf.TokenListOp()
    items = list(current.prependedItems)
    if api not in items:
        spec.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=[*items, api]))


__all__ = ["LOOKS", "apply_api", "author_material", "author_palette", "bind_material", "material_name"]
