"""Registration of the project's rules as UsdValidation validators, and ``check_stage`` that runs them with USD's."""

from __future__ import annotations

import threading
from pathlib import Path

from pxr import UsdValidation as V

from ..stage import open_stage
from .connectivity import CONNECTIVITY, connectivity_errors
from .findings import _SEVERITY, KEYWORD, Issue, _err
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
from .scene import SCENE, scene_errors


def _guard(name: str, fn):
    """Wrap a check so a Python bug surfaces as one validation error, never a crash inside USD."""

    def task(stage, *_):
        try:
            return fn(stage)
        except Exception as err:  # noqa: BLE001 - reported as a validation error
            return [_err("ValidatorFailed", stage, "/", f"{name} failed: {type(err).__name__}: {err}")]

    return task


_lock = threading.Lock()
# (name, doc, rule) in the order check reports them
_PROJECT = (
    (LAYER_METADATA, "Every layer of the root layer stack has upAxis, metersPerUnit, timeCodesPerSecond, "
     "defaultPrim.", layer_metadata_errors),
    (SCHEMA_TYPES, "The usdinteract schema is registered and its prim types resolve.", schema_type_errors),
    (LIBRARY, "Action graph, units and poses of a usdinteract library are consistent.", library_errors),
    (PATCHES, "Interaction patches: actors, their units and start times follow the pattern; characters are "
     "bound to animations.", patch_errors),
    # kept apart from LibraryInvariants, which compose requires to pass: these warn about what compose can do
    (LIBRARY_GRAPH, "Library action graph: disconnected poses, poses without locomotion, attacks without "
     "reactions; synthesised units no faster than the source.", library_graph_errors),
    (CONNECTIVITY, "Stored connectivity entries obey the seed's temporal/spatial rules.", connectivity_errors),
    (SCENE, "Scene stage: characters are bound SkelRoots; events' patch and characters resolve and their times "
     "agree with the animation.", scene_errors),
    (STRIKES, "Hit reactions play where the blow reaches: the share of hits within 0.15 m of the struck bone at "
     "the attack's key frame (warns below 97 %).", strike_errors),
    (SKATING, "Composed scene: feet on the ground slide at most 1.1 times as often as in the library's own clips "
     "(warns above).", skating_errors),
)


def register_validators() -> list[str]:
    """Register the project's validators with UsdValidation (idempotent); returns their names."""
    reg = V.ValidationRegistry()
    with _lock:
        for name, doc, fn in _PROJECT:
            if not reg.HasValidator(name):
                md = V.ValidatorMetadata(name=name, doc=doc, keywords=[KEYWORD], schemaTypes=[],
                                         isTimeDependent=False, isSuite=False)
                reg.RegisterStageValidator(md, _guard(name, fn))
    return [n for n, _, _ in _PROJECT]


def all_validators() -> list:
    """USD's registered validators that are not suites, plus ours (usdchecker's set + the method's)."""
    register_validators()
    reg = V.ValidationRegistry()
    out = []
    for v in reg.GetOrLoadAllValidators():
        # A validator whose plugin cannot load comes back empty: skip it rather than fail the check.
        if v is None or v.GetMetadata().isSuite:
            continue
        out.append(v)
    return sorted(out, key=lambda v: v.GetMetadata().name)


def _site_path(site) -> str:
    if site.IsPrim():
        return str(site.GetPrim().GetPath())
    if site.IsProperty():
        return str(site.GetProperty().GetPath())
    spec = site.GetPrimSpec() or site.GetPropertySpec()
    if spec:
        layer = site.GetLayer()
        return f"{layer.identifier if layer else ''}{'' if spec.path.IsAbsoluteRootPath() else spec.path}"
    layer = site.GetLayer()
    return layer.identifier if layer else ""


def check_stage(path: str | Path) -> list[Issue]:
    """Validate a stage file: USD's validators and the project's invariants, sorted by severity and site."""
    stage = open_stage(path)
    ours = {name: _guard(name, fn) for name, _, fn in _PROJECT}
    usd = [v for v in all_validators() if v.GetMetadata().name not in ours]
    found = [(None, e) for e in V.ValidationContext(usd).Validate(stage)]
    # the project's rules one after another on this thread: run by UsdValidation they all start at once on its
    # threads and, being Python, take turns on the GIL (a 2,000-character scene's check took twice as long)
    found += [(name, e) for name, rule in ours.items() for e in rule(stage)]
    issues = []
    for name, e in found:
        if e.HasNoError():
            continue
        v = e.GetValidator()
        vname = name or (v.GetMetadata().name if v else e.GetName())
        sites = [s for s in e.GetSites()]
        site = _site_path(sites[0]) if sites else ""
        issues.append(Issue(_SEVERITY.get(e.GetType(), "error"), vname, e.GetMessage(), site))
    order = {"error": 0, "warning": 1, "info": 2}
    return sorted(set(issues), key=lambda i: (order.get(i.severity, 3), i.site, i.validator, i.message))

