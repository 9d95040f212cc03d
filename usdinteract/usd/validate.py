"""``usdinteract check``: USD's own validators plus the project's invariants, as UsdValidation validators.

usd-core 26.11 accepts validators registered from Python
(``ValidationRegistry().RegisterStageValidator(metadata, fn)``, no plugin
needed), so the method invariants run inside the same ``ValidationContext``
as USD's validators (what usdchecker runs) and any UsdValidation client sees
them too. They are registered on first use under ``usdInteractValidators:*``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

from pxr import Sdf, Usd, UsdSkel
from pxr import UsdValidation as V

from ..errors import UsdInteractError
from . import schema as S

PREFIX = "usdInteractValidators:"
KEYWORD = "UsdInteractValidators"
LAYER_METADATA = PREFIX + "LayerMetadata"
SCHEMA_TYPES = PREFIX + "SchemaTypes"
LIBRARY = PREFIX + "LibraryInvariants"

_SEVERITY = {V.ValidationErrorType.Error: "error", V.ValidationErrorType.Warn: "warning",
             V.ValidationErrorType.Info: "info"}


@dataclass(frozen=True)
class Issue:
    """One finding: ``severity`` error/warning/info, the validator's name, a message, the prim/site path."""

    severity: str
    validator: str
    message: str
    site: str = ""

    @property
    def is_error(self) -> bool:
        return self.severity == "error"

    def __str__(self) -> str:
        where = f" <{self.site}>" if self.site else ""
        return f"{self.severity.upper():7s} {self.validator}{where}: {self.message}"


# --- the project's invariants ----------------------------------------------
def _err(name: str, stage: Usd.Stage, path: str | Sdf.Path, msg: str) -> V.ValidationError:
    site = V.ValidationErrorSite(stage, Sdf.Path(str(path)))
    return V.ValidationError(name, V.ValidationErrorType.Error, [site], msg)


def _layer_err(name: str, layer: Sdf.Layer, msg: str) -> V.ValidationError:
    site = V.ValidationErrorSite(layer, Sdf.Path.absoluteRootPath)
    return V.ValidationError(name, V.ValidationErrorType.Error, [site], msg)


def layer_metadata_errors(stage: Usd.Stage) -> list[V.ValidationError]:
    """Every layer of the root layer stack has upAxis, metersPerUnit, timeCodesPerSecond, defaultPrim."""
    out = []
    for layer in stage.GetLayerStack(includeSessionLayers=False):
        root = layer.pseudoRoot
        missing = [k for k in ("upAxis", "metersPerUnit") if not root.HasInfo(k)]
        if not layer.HasTimeCodesPerSecond():
            missing.append("timeCodesPerSecond")
        if not layer.defaultPrim:
            missing.append("defaultPrim")
        if missing:
            out.append(_layer_err("MissingLayerMetadata", layer, f"layer lacks {', '.join(missing)}"))
    return out


def schema_type_errors(stage: Usd.Stage) -> list[V.ValidationError]:
    """The schema is registered and every UsdInteract-typed prim resolves to its schema."""
    if not S.schema_registered():
        return [_err("SchemaNotRegistered", stage, "/", "the usdinteract schema is not registered "
                     "(import usdinteract before USD builds its schema registry)")]
    out = []
    for prim in stage.TraverseAll():
        t = prim.GetTypeName()
        if t.startswith("UsdInteract"):
            info = prim.GetPrimTypeInfo()
            if t not in S.PRIM_TYPES or info.GetSchemaTypeName() != t:
                out.append(_err("UnknownSchemaType", stage, prim.GetPath(), f"type {t} is not a usdinteract schema"))
    return out


def _targets(prim: Usd.Prim, name: str) -> list[Sdf.Path]:
    r = prim.GetRelationship(name)
    return list(r.GetTargets()) if r else []


def _check_target(stage, owner, rel_name, want_type, want_label, out, exactly_one=True) -> Usd.Prim | None:
    targets = _targets(owner, rel_name)
    if exactly_one and len(targets) != 1:
        out.append(_err("BadRelationship", stage, owner.GetPath(),
                        f"{rel_name} must target exactly one {want_label}, has {len(targets)}"))
        return None
    for t in targets:
        p = stage.GetPrimAtPath(t)
        if not p:
            out.append(_err("MissingTarget", stage, owner.GetPath(), f"{rel_name} targets missing prim {t}"))
        elif not (p.GetTypeName() == want_type if isinstance(want_type, str) else p.IsA(want_type)):
            out.append(_err("WrongTargetType", stage, owner.GetPath(),
                            f"{rel_name} targets {t} of type {p.GetTypeName() or 'none'}, expected {want_label}"))
        else:
            return p
    return None


def _sample_range(anim: Usd.Prim) -> tuple[float, float] | None:
    times: list[float] = []
    for name in ("translations", "rotations", "scales"):
        a = anim.GetAttribute(name)
        if a:
            times.extend(a.GetTimeSamples())
    return (min(times), max(times)) if times else None


def unit_errors(stage: Usd.Stage, unit: Usd.Prim) -> list[V.ValidationError]:
    """One ActionUnit's invariants: label, animation, frame range, key frame, poses."""
    out: list[V.ValidationError] = []
    path = unit.GetPath()
    label = unit.GetAttribute("label").Get()
    if not label:
        out.append(_err("MissingLabel", stage, path, "ActionUnit has no label"))
    start, end = unit.GetAttribute("startFrame").Get(), unit.GetAttribute("endFrame").Get()
    key = unit.GetAttribute("keyFrame").Get()
    if start is None or end is None or start > end:
        out.append(_err("BadFrameRange", stage, path, f"frame range [{start}, {end}] is empty or unset"))
    anim = _check_target(stage, unit, "animation", UsdSkel.Animation, "SkelAnimation", out)
    if anim is not None and start is not None and end is not None:
        rng = _sample_range(anim)
        if rng is None:
            out.append(_err("BadFrameRange", stage, path, f"animation {anim.GetPath()} has no time samples"))
        elif start < rng[0] or end > rng[1]:
            out.append(_err("BadFrameRange", stage, path, f"frames [{start}, {end}] outside the animation's "
                            f"samples [{rng[0]:g}, {rng[1]:g}] ({anim.GetPath()})"))
    if key is not None and key != -1 and start is not None and end is not None and not start <= key <= end:
        out.append(_err("BadKeyFrame", stage, path, f"keyFrame {key} outside [{start}, {end}]"))
    for r in ("startPose", "endPose"):
        _check_target(stage, unit, r, S.STANDARD_POSE, "StandardPose", out)
    return out


def library_errors(stage: Usd.Stage) -> list[V.ValidationError]:
    """Action graph invariants: every unit valid, the graph's rels list exactly its units and poses."""
    out: list[V.ValidationError] = []
    graphs = [p for p in stage.Traverse() if p.GetTypeName() == S.ACTION_GRAPH]
    dp = stage.GetDefaultPrim()
    if dp and dp.GetName() == "Library" and not stage.GetPrimAtPath("/Library/Actions"):
        out.append(_err("MissingActionGraph", stage, dp.GetPath(), "library has no /Library/Actions"))
    elif dp and dp.GetName() == "Library" and stage.GetPrimAtPath("/Library/Actions").GetTypeName() != S.ACTION_GRAPH:
        p = stage.GetPrimAtPath("/Library/Actions")
        out.append(_err("WrongPrimType", stage, p.GetPath(),
                        f"is {p.GetTypeName() or 'untyped'}, expected {S.ACTION_GRAPH}"))
    for g in graphs:
        for rel_name, type_name in (("standardPoses", S.STANDARD_POSE), ("actionUnits", S.ACTION_UNIT)):
            targets = _targets(g, rel_name)
            if len(set(targets)) != len(targets):
                out.append(_err("DuplicateTarget", stage, g.GetPath(), f"{rel_name} lists a prim twice"))
            for t in targets:
                p = stage.GetPrimAtPath(t)
                if not p:
                    out.append(_err("MissingTarget", stage, g.GetPath(), f"{rel_name} targets missing prim {t}"))
                elif p.GetTypeName() != type_name:
                    out.append(_err("WrongPrimType", stage, p.GetPath(), f"listed in {g.GetPath()}.{rel_name} "
                                    f"but is {p.GetTypeName() or 'untyped'}, expected {type_name}"))
            children = {c.GetPath() for c in Usd.PrimRange(g) if c.GetTypeName() == type_name}
            for c in sorted(children - set(targets)):
                out.append(_err("UnlistedPrim", stage, c, f"{type_name} not listed in {g.GetPath()}.{rel_name}"))
    for unit in stage.Traverse():
        if unit.GetTypeName() == S.ACTION_UNIT:
            out.extend(unit_errors(stage, unit))
    return out


def _guard(name: str, fn):
    """Wrap a check so a Python bug surfaces as one validation error, never a crash inside USD."""

    def task(stage, *_):
        try:
            return fn(stage)
        except Exception as err:  # noqa: BLE001 - reported as a validation error
            return [_err("ValidatorFailed", stage, "/", f"{name} failed: {type(err).__name__}: {err}")]

    return task


_lock = threading.Lock()
_PROJECT = (
    (LAYER_METADATA, "Every layer of the root layer stack has upAxis, metersPerUnit, timeCodesPerSecond, "
     "defaultPrim.", layer_metadata_errors),
    (SCHEMA_TYPES, "The usdinteract schema is registered and its prim types resolve.", schema_type_errors),
    (LIBRARY, "Action graph, units and poses of a usdinteract library are consistent.", library_errors),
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
    where = str(path)
    if not Path(path).is_file():
        raise UsdInteractError("no such file", where=where)
    try:
        stage = Usd.Stage.Open(where, Usd.Stage.LoadAll)
    except Exception as err:  # pxr.Tf.ErrorException: keep its last line
        raise UsdInteractError(f"cannot open stage: {str(err).strip().splitlines()[-1]}", where=where) from None
    if stage is None:
        raise UsdInteractError("cannot open stage", where=where)
    errors = V.ValidationContext(all_validators()).Validate(stage)
    issues = []
    for e in errors:
        if e.HasNoError():
            continue
        v = e.GetValidator()
        vname = v.GetMetadata().name if v else e.GetName()
        sites = [s for s in e.GetSites()]
        site = _site_path(sites[0]) if sites else ""
        issues.append(Issue(_SEVERITY.get(e.GetType(), "error"), vname, e.GetMessage(), site))
    order = {"error": 0, "warning": 1, "info": 2}
    return sorted(set(issues), key=lambda i: (order.get(i.severity, 3), i.site, i.validator, i.message))


def format_issues(issues: list[Issue]) -> str:
    """A readable list, one issue per line, with a summary line at the end."""
    if not issues:
        return "no issues"
    lines = [str(i) for i in issues]
    n_err = sum(i.severity == "error" for i in issues)
    lines.append(f"{len(issues)} issue(s), {n_err} error(s)")
    return "\n".join(lines)


def has_errors(issues: list[Issue]) -> bool:
    return any(i.is_error for i in issues)
