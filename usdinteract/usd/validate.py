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

from pxr import Sdf, Usd, UsdGeom, UsdSkel
from pxr import UsdValidation as V

from ..errors import UsdInteractError
from . import names as N
from . import schema as S
from .patches_io import played_units
from .stage import authored, object_name, open_stage

PREFIX = "usdInteractValidators:"
KEYWORD = "UsdInteractValidators"
LAYER_METADATA = PREFIX + "LayerMetadata"
SCHEMA_TYPES = PREFIX + "SchemaTypes"
LIBRARY = PREFIX + "LibraryInvariants"
PATCHES = PREFIX + "PatchInvariants"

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
    label = unit.GetAttribute(N.LABEL).Get()
    if not label:
        out.append(_err("MissingLabel", stage, path, "ActionUnit has no label"))
    start, end = unit.GetAttribute(N.START_FRAME).Get(), unit.GetAttribute(N.END_FRAME).Get()
    key = unit.GetAttribute(N.KEY_FRAME).Get()
    if start is None or end is None or start > end:
        out.append(_err("BadFrameRange", stage, path, f"frame range [{start}, {end}] is empty or unset"))
    anim = _check_target(stage, unit, N.ANIMATION, UsdSkel.Animation, "SkelAnimation", out)
    if anim is not None and start is not None and end is not None:
        rng = _sample_range(anim)
        if rng is None:
            out.append(_err("BadFrameRange", stage, path, f"animation {anim.GetPath()} has no time samples"))
        elif start < rng[0] or end > rng[1]:
            out.append(_err("BadFrameRange", stage, path, f"frames [{start}, {end}] outside the animation's "
                            f"samples [{rng[0]:g}, {rng[1]:g}] ({anim.GetPath()})"))
    if key is not None and key != -1 and start is not None and end is not None and not start <= key <= end:
        out.append(_err("BadKeyFrame", stage, path, f"keyFrame {key} outside [{start}, {end}]"))
    for r in (N.START_POSE, N.END_POSE):
        _check_target(stage, unit, r, S.STANDARD_POSE, "StandardPose", out)
    return out


def library_errors(stage: Usd.Stage) -> list[V.ValidationError]:
    """Action graph invariants: every unit valid, the graph's rels list exactly its units and poses."""
    out: list[V.ValidationError] = []
    graphs = [p for p in stage.Traverse() if p.GetTypeName() == S.ACTION_GRAPH]
    dp = stage.GetDefaultPrim()
    is_library = dp and dp.GetName() == N.LIBRARY_PRIM
    if is_library and not stage.GetPrimAtPath(N.ACTIONS):
        out.append(_err("MissingActionGraph", stage, dp.GetPath(), f"library has no {N.ACTIONS}"))
    elif is_library and stage.GetPrimAtPath(N.ACTIONS).GetTypeName() != S.ACTION_GRAPH:
        p = stage.GetPrimAtPath(N.ACTIONS)
        out.append(_err("WrongPrimType", stage, p.GetPath(),
                        f"is {p.GetTypeName() or 'untyped'}, expected {S.ACTION_GRAPH}"))
    for g in graphs:
        for rel_name, type_name in ((N.STANDARD_POSES, S.STANDARD_POSE), (N.ACTION_UNITS, S.ACTION_UNIT)):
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


def library_graph_errors(stage: Usd.Stage) -> list[V.ValidationError]:
    """Why the library cannot compose (actions.diagnose): graph holes as warnings, synthesised units
    faster than the source as errors. A library that does not read back is left to LibraryInvariants."""
    from ..actions.diagnose import library_findings
    from .library_io import read_library

    dp = stage.GetDefaultPrim()
    path = stage.GetRootLayer().realPath
    if not path or not dp or dp.GetName() != N.LIBRARY_PRIM or not stage.GetPrimAtPath(N.ACTIONS):
        return []
    if not path:
        return []
    try:
        library = read_library(path)
    except UsdInteractError:
        return []
    out = []
    for f in library_findings(library):
        site = V.ValidationErrorSite(stage, Sdf.Path(N.ACTIONS))
        kind = V.ValidationErrorType.Error if f.severity == "error" else V.ValidationErrorType.Warn
        out.append(V.ValidationError(f.code, kind, [site], f.message))
    return out


def actor_errors(stage: Usd.Stage, actor: Usd.Prim) -> tuple[list[V.ValidationError], list[tuple[str, float]]]:
    """One PatchActor's invariants; also returns its played (label, start time) list for the order check."""
    out: list[V.ValidationError] = []
    path = actor.GetPath()
    targets = _targets(actor, N.ACTOR_UNITS)
    labels: list[str | None] = []
    for t in targets:
        p = stage.GetPrimAtPath(t)
        if not p or p.GetTypeName() != S.ACTION_UNIT:
            out.append(_err("WrongTargetType", stage, path, f"units targets {t}, "
                            f"{'a ' + (p.GetTypeName() or 'untyped') + ' prim' if p else 'a missing prim'}, "
                            f"expected {S.ACTION_UNIT}"))
            labels.append(None)
        else:
            labels.append(p.GetAttribute(N.LABEL).Get())
    if not targets:
        out.append(_err("BadRelationship", stage, path, "units targets no ActionUnit"))
    times_attr = actor.GetAttribute(N.UNIT_START_TIMES)
    times = list(times_attr.Get() or []) if times_attr else []
    order_attr = actor.GetAttribute(N.UNIT_ORDER)
    order = list(order_attr.Get()) if order_attr and order_attr.HasAuthoredValue() else list(range(len(targets)))
    played: list[tuple[str, float]] = []
    if len(times) != len(order) or any(i < 0 or i >= len(targets) for i in order):
        out.append(_err("UnitTimesMismatch", stage, path, f"unitStartTimes has {len(times)} values for "
                        f"{len(order)} played units ({len(targets)} unit targets)"))
    else:
        if any(b < a for a, b in zip(times, times[1:], strict=False)):
            out.append(_err("UnitTimesOrder", stage, path, f"unitStartTimes decrease: {list(times)}"))
        played = [(labels[i], float(t)) for i, t in zip(order, times, strict=True)]
    for r in (N.START_POSE, N.END_POSE):
        if _targets(actor, r):
            _check_target(stage, actor, r, S.STANDARD_POSE, "StandardPose", out)
    skels = [p for p in Usd.PrimRange(actor) if p.IsA(UsdSkel.Skeleton)]
    if not skels:
        out.append(_err("MissingCharacter", stage, path, "PatchActor holds no Skeleton"))
    for sk in skels:
        _check_target(stage, sk, "skel:animationSource", UsdSkel.Animation, "SkelAnimation", out)
    return out, played


def patch_errors(stage: Usd.Stage) -> list[V.ValidationError]:
    """InteractionPatch invariants: actors valid, units are ActionUnits, the pattern's start order holds."""
    out: list[V.ValidationError] = []
    for patch in stage.Traverse():
        if patch.GetTypeName() != S.INTERACTION_PATCH:
            continue
        path = patch.GetPath()
        played: dict[int, list[tuple[str, float]]] = {}
        entries = list(patch.GetAttribute(N.PATTERN).Get() or [])
        # two actors at least; as many as the pattern names or the patch holds (Actor3, Actor4)
        named = [int(c) for c, _, _ in (str(e).partition(":") for e in entries) if c.strip().isdigit()]
        held = [c for c in range(1, 5) if patch.GetChild(N.actor_name(c))]
        n_actors = max([len(N.ACTOR_CHARACTERS), *named, *held])
        for c in range(1, n_actors + 1):
            actor = patch.GetChild(N.actor_name(c))
            if not actor or actor.GetTypeName() != S.PATCH_ACTOR:
                out.append(_err("MissingActor", stage, path, f"no {S.PATCH_ACTOR} child '{N.actor_name(c)}'"))
                continue
            cid = actor.GetAttribute(N.CHARACTER_ID).Get()
            if cid != c:
                out.append(_err("BadCharacterId", stage, actor.GetPath(), f"characterId is {cid}, expected {c}"))
            if c > 2:
                missing = [n for n in (N.R, N.THETA1, N.THETA2, N.DELAY)
                           if not (actor.GetAttribute(n) and actor.GetAttribute(n).HasAuthoredValue())]
                if missing:
                    out.append(_err("MissingPlacement", stage, actor.GetPath(), f"actor {c} has no "
                                    f"{', '.join(missing)} (its placement relative to character 1)"))
            errs, played[c] = actor_errors(stage, actor)
            out.extend(errs)
        if not entries:
            out.append(_err("MissingPattern", stage, path, "pattern has no entries"))
        if len(played) < n_actors or not all(played.values()):
            continue
        count = dict.fromkeys(played, 0)
        prev = None
        for e in entries:
            c_s, _, label = str(e).partition(":")
            c = int(c_s) if c_s.strip().isdigit() else -1
            if c not in played or count[c] >= len(played[c]):
                out.append(_err("PatternMismatch", stage, path, f"entry {e!r} has no matching unit"))
                break
            got, t = played[c][count[c]]
            count[c] += 1
            if got != label:
                out.append(_err("PatternMismatch", stage, path, f"entry {e!r} is played by a {got!r} unit"))
            if prev is not None and t < prev[1] - 1e-6:
                out.append(_err("PatternOrder", stage, path, f"entry {e!r} starts at {t:g} s, before "
                                f"{prev[0]!r} at {prev[1]:g} s"))
            prev = (e, t)
        for c in played:
            if count[c] != len(played[c]):
                out.append(_err("PatternMismatch", stage, path, f"character {c} plays {len(played[c])} units, "
                                f"the pattern names {count[c]}"))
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
    (PATCHES, "Interaction patches: actors, their units and start times follow the pattern; characters are "
     "bound to animations.", patch_errors),
)


# Kept apart from LibraryInvariants, which compose requires to pass: these warn about what compose can do.
LIBRARY_GRAPH = PREFIX + "LibraryGraph"
_PROJECT = (*_PROJECT, (LIBRARY_GRAPH, "Library action graph: disconnected poses, poses without locomotion, attacks "
                        "without reactions; synthesised units no faster than the source.", library_graph_errors))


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


# --- connectivity invariants (usdinteract.connect) ---------------------------
# Kept in its own block: re-checks every stored entry of each ConnectivityTable
# against the rules the builder applied (indices, kinds, cases, character
# maps, pose continuity, shared action units) and names the entry index.
CONNECTIVITY = PREFIX + "ConnectivityInvariants"
MAX_ENTRY_ERRORS = 20  # per table and rule; the rest are summarised in one error


def _actor_info(stage: Usd.Stage, patch: Usd.Prim, char: int) -> tuple[str, str, list[str]]:
    """(start pose, end pose, ordered unit names) of a patch's actor, as authored."""
    actor = patch.GetChild(N.actor_name(char))
    if not actor:
        return "", "", []

    def pose(rel_name: str, fallback: str) -> str:
        t = _targets(actor, rel_name)
        if t:
            return str(t[0])
        return str(authored(actor, fallback, ""))

    names = []
    for t in _targets(actor, N.ACTOR_UNITS):
        p = stage.GetPrimAtPath(t)
        names.append(object_name(p) if p else t.name)
    order = authored(actor, N.UNIT_ORDER)
    if order is not None:
        names = [names[i] for i in order if 0 <= i < len(names)]
    return pose(N.START_POSE, N.START_POSE_NAME), pose(N.END_POSE, N.END_POSE_NAME), names


def connectivity_table_errors(stage: Usd.Stage, prim: Usd.Prim) -> list[V.ValidationError]:
    """One ConnectivityTable's entries re-checked; each error names the prim and the entry index."""
    import numpy as np

    from ..connect.logic import (
        GROUP_SPATIAL_CASE,
        GROUP_TEMPORAL_CASE,
        SPATIAL_SHARED,
        TEMPORAL_MAP,
        spatial_map,
    )
    from .connectivity_io import stale_reason, table_from_prim

    path = prim.GetPath()
    try:
        t = table_from_prim(stage, prim, str(stage.GetRootLayer().identifier))
    except UsdInteractError as err:
        return [_err("BadConnectivityTable", stage, path, err.message)]
    stale = stale_reason(stage, prim)
    if stale:  # its entries index other patches: checking them would only repeat this
        return [_err("StaleConnectivityTable", stage, path, stale)]
    out: list[V.ValidationError] = []
    targets = _targets(prim, N.TABLE_PATCHES)
    n = len(targets)
    patches = []
    for tp in targets:
        p = stage.GetPrimAtPath(tp)
        if not p or p.GetTypeName() != S.INTERACTION_PATCH:
            out.append(_err("MissingTarget", stage, path, f"patches targets {tp}, not an InteractionPatch"))
            patches.append(None)
        else:
            patches.append(p)
    n_chars = [0 if p is None else max(2, sum(1 for c in range(1, 5) if p.GetChild(N.actor_name(c))))
               for p in patches]
    info = [None if p is None else tuple(_actor_info(stage, p, c) for c in range(1, k + 1))
            for p, k in zip(patches, n_chars, strict=True)]

    def report(rule: str, bad: np.ndarray, why) -> None:
        idx = np.nonzero(bad)[0]
        for e in idx[:MAX_ENTRY_ERRORS]:
            out.append(_err(rule, stage, path, f"entry {int(e)}: {why(int(e))}"))
        if idx.size > MAX_ENTRY_ERRORS:
            out.append(_err(rule, stage, path, f"{idx.size - MAX_ENTRY_ERRORS} more entries break this rule"))

    src, tgt, kind, case, cmap = t.source, t.target, t.kind, t.case, t.character_map
    bad_idx = (src < 0) | (src >= n) | (tgt < 0) | (tgt >= n)
    report("EntryIndexOutOfRange", bad_idx, lambda e: f"source {src[e]} / target {tgt[e]} outside 0..{n - 1}")
    group = ((kind == 0) & (case == GROUP_TEMPORAL_CASE)) | ((kind == 1) & (case == GROUP_SPATIAL_CASE))
    bad_kind = (kind > 1) | (((kind == 0) & (case > 5)) | ((kind == 1) & (case > 4))) & ~group
    report("BadEntryCase", bad_kind, lambda e: f"kind {kind[e]} case {case[e]} is not a seed disjunct")
    ok = ~(bad_idx | bad_kind)
    # B's characters past the map's first two are -1 (none) for two-character B
    width = cmap.shape[1]
    nb = np.array([n_chars[b] if ok[e] else 2 for e, b in enumerate(tgt)], np.int64).reshape(-1)
    na = np.array([n_chars[a] if ok[e] else 2 for e, a in enumerate(src)], np.int64).reshape(-1)
    cols = np.arange(1, width + 1)[None, :]
    inside = cols <= nb[:, None]
    expected = np.full((len(t), width), -1, np.int32)
    two = ok & ~group & (na == 2) & (nb == 2)
    tm = two & (kind == 0)
    expected[tm, :2] = np.array(TEMPORAL_MAP)[case[tm]]
    sm = two & (kind == 1) & (case < 4)
    expected[sm, :2] = np.array([spatial_map(*s) for s in SPATIAL_SHARED])[case[sm]]
    sub = two & (kind == 1) & (case == 4)
    head = cmap[:, :2]
    sub_ok = ((head[:, 0] == 0) ^ (head[:, 1] == 0)) & np.all((head >= 0) & (head <= 2), axis=1) \
        & np.all(cmap[:, 2:] == -1, axis=1)
    # one of B's characters is one of A's, its others newcomers, none past B's characters
    group_ok = (np.sum((cmap > 0) & inside, axis=1) == 1) & np.all(np.where(inside, cmap >= 0, cmap == -1), axis=1) \
        & np.all(cmap <= na[:, None], axis=1)
    bad_map = (two & ~sub & np.any(cmap != expected, axis=1)) | (sub & ~sub_ok) | (ok & group & ~group_ok) \
        | (ok & ~group & ~two)
    report("BadCharacterMap", bad_map, lambda e: f"characterMap {tuple(cmap[e])} does not fit "
           f"{'temporal' if kind[e] == 0 else 'spatial'} case {case[e]}")
    ok &= ~bad_map

    def continuity(e: int) -> str | None:
        ia, ib = info[src[e]], info[tgt[e]]
        if ia is None or ib is None:
            return "a patch it names is missing"
        for j in range(1, len(ib) + 1):
            i = int(cmap[e, j - 1])
            if i <= 0:
                continue
            if kind[e] == 0 and ia[i - 1][1] != ib[j - 1][0]:
                return f"A(char {i}) ends in {ia[i - 1][1] or '?'} but B(char {j}) starts in {ib[j - 1][0] or '?'}"
            if kind[e] == 1:
                ua, ub = ia[i - 1][2], ib[j - 1][2]
                if case[e] == 4:
                    hit = any(ua[p:p + len(ub)] == ub for p in range(len(ua) - len(ub) + 1))
                else:
                    hit = any(ua[-k:] == ub[:k] for k in range(1, min(len(ua), len(ub)) + 1))
                if not hit:
                    return (f"A(char {i}) units {ua} and B(char {j}) units {ub} share no "
                            f"{'contained run' if case[e] == 4 else 'end/start units'}")
        return None

    reasons = {}
    for e in np.nonzero(ok)[0]:
        why = continuity(int(e))
        if why:
            reasons[int(e)] = why
    bad_cont = np.zeros(len(t), bool)
    bad_cont[list(reasons)] = True
    report("BrokenContinuity", bad_cont, lambda e: f"{t.patches[src[e]]} -> {t.patches[tgt[e]]}: {reasons[e]}")
    return out


def connectivity_errors(stage: Usd.Stage) -> list[V.ValidationError]:
    """Every ConnectivityTable prim of the stage re-checked."""
    out: list[V.ValidationError] = []
    for prim in stage.Traverse():
        if prim.GetTypeName() == S.CONNECTIVITY_TABLE:
            out.extend(connectivity_table_errors(stage, prim))
    return out


_PROJECT = (*_PROJECT, (CONNECTIVITY, "Stored connectivity entries obey the seed's temporal/spatial rules.",
                        connectivity_errors))


# --- scene invariants (usdinteract.usd.scene_io) ------------------------------
# A scene stage is recognised by /Scene/Characters; other stages pass untouched.
# Events are checked against the timeline the writer records on each character's
# SkelAnimation (usdinteract:segmentUnits / segmentStarts / segmentPatches): the
# k-th character of an event starts its patch's actor-k units at the event start
# plus each unit's start time, until the stage ends or a later event of that
# character takes it over (a spatial join replaces its remaining units). Units
# are matched by name and frame, not by the patch label: one segment can serve
# two patches (a spatial join relabels the shared character's ongoing unit).
SCENE = PREFIX + "SceneInvariants"
_SAMPLED = ("translations", "rotations", "scales")


def _warn(name: str, stage: Usd.Stage, path: str | Sdf.Path, msg: str) -> V.ValidationError:
    site = V.ValidationErrorSite(stage, Sdf.Path(str(path)))
    return V.ValidationError(name, V.ValidationErrorType.Warn, [site], msg)


def _sample_sites(anim: Usd.Prim, clip_layers: dict) -> list[tuple[str, dict[str, tuple] | None]]:
    """(where, {attr: sample times}) for every layer that can hold ``anim``'s joint samples.

    The anchoring prim stack plus, when the prim is sequenced by value clips,
    each clip asset at its clip prim path (opened once per asset and path, so
    a crowd sharing one units layer costs one read). Comparing per layer is
    what the rule means ("authored with the same time samples") and avoids
    ``UsdAttribute.GetTimeSamples``, which expands every clip's samples into
    scene time (seconds per character on long shots). ``None``: a clip asset
    that does not open.
    """
    out: list[tuple[str, dict[str, tuple] | None]] = []
    for spec in anim.GetPrimStack():
        layer = spec.layer
        times = {n: tuple(layer.ListTimeSamplesForPath(spec.path.AppendProperty(n))) for n in _SAMPLED}
        if any(times.values()):
            out.append((f"{layer.identifier}<{spec.path}>", times))
    clips = Usd.ClipsAPI(anim).GetClips()  # NB: ClipsAPI.GetClipSets() aborts usd-core 26.11 on some prims
    api = Usd.ClipsAPI(anim)
    for set_name in sorted(clips):
        prim_path = api.GetClipPrimPath(set_name)
        if not prim_path:
            continue
        path = Sdf.Path(prim_path)
        for asset in api.ComputeClipAssetPaths(set_name):
            key = (asset.resolvedPath or asset.path, str(path))
            if key not in clip_layers:
                layer = Sdf.Layer.FindOrOpen(asset.resolvedPath) if asset.resolvedPath else None
                clip_layers[key] = None if layer is None else {
                    n: tuple(layer.ListTimeSamplesForPath(path.AppendProperty(n))) for n in _SAMPLED}
            out.append((f"{asset.path}<{path}>", clip_layers[key]))
    return out


def scene_character_errors(stage: Usd.Stage, prim: Usd.Prim, cache: UsdSkel.Cache,
                           clip_layers: dict | None = None) -> list[V.ValidationError]:
    """A scene character is a SkelRoot whose Skeleton is bound to exactly one SkelAnimation."""
    out: list[V.ValidationError] = []
    path = prim.GetPath()
    if not prim.IsA(UsdSkel.Root):
        return [_err("CharacterNotSkelRoot", stage, path, f"is {prim.GetTypeName() or 'untyped'}, expected SkelRoot")]
    srcs = list(UsdSkel.BindingAPI(prim).GetAnimationSourceRel().GetTargets())
    if len(srcs) != 1:
        out.append(_err("UnboundCharacter", stage, path, f"skel:animationSource must target one SkelAnimation, "
                        f"has {len(srcs)}"))
    elif not stage.GetPrimAtPath(srcs[0]) or not stage.GetPrimAtPath(srcs[0]).IsA(UsdSkel.Animation):
        out.append(_err("UnboundCharacter", stage, path, f"skel:animationSource target {srcs[0]} is not a "
                        "SkelAnimation"))
    pred = Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)
    cache.Populate(UsdSkel.Root(prim), pred)
    skels = [p for p in Usd.PrimRange(prim, pred) if p.IsA(UsdSkel.Skeleton)]
    if not skels:
        out.append(_err("CharacterWithoutSkeleton", stage, path, "SkelRoot holds no Skeleton"))
    else:
        q = cache.GetSkelQuery(UsdSkel.Skeleton(skels[0]))
        if not q or not q.GetAnimQuery():
            out.append(_err("UnboundCharacter", stage, path, f"Skeleton {skels[0].GetPath()} resolves no animation"))
        else:
            parents = list(q.GetTopology().GetParentIndices())
            if any(p >= j for j, p in enumerate(parents)):
                out.append(_err("JointOrder", stage, path, "joints must be listed parents first"))
    if len(srcs) == 1 and stage.GetPrimAtPath(srcs[0]):
        anim = stage.GetPrimAtPath(srcs[0])
        sites = _sample_sites(anim, {} if clip_layers is None else clip_layers)
        if not sites:
            out.append(_err("AnimationSamples", stage, srcs[0], "no joint time samples (translations, rotations, "
                            "scales) in any layer or value clip"))
        for where, times in sites:
            if times is None:
                out.append(_err("AnimationSamples", stage, srcs[0], f"value clip {where} cannot be opened"))
            elif len(set(times.values())) != 1:
                out.append(_err("AnimationSamples", stage, srcs[0], f"translations, rotations and scales must all "
                                f"be authored with the same time samples (they differ in {where})"))
    return out


class _SceneIndex:
    """What the event checks share: each character's written timeline, each patch's actor plans, events."""

    def __init__(self, stage: Usd.Stage, events: list[Usd.Prim]) -> None:
        self.stage = stage
        self.fps = stage.GetTimeCodesPerSecond()
        self._timelines: dict[Sdf.Path, tuple | None] = {}
        self._actors: dict[tuple[Sdf.Path, int], list[tuple[str, float]] | None] = {}
        self.windows: dict[Sdf.Path, list[tuple[float, float, str, Sdf.Path]]] = {}
        for ev in events:
            t0, t1 = authored(ev, N.START_TIME), authored(ev, N.END_TIME)
            name = authored(ev, N.PATCH_NAME)
            if t0 is None or t1 is None:
                continue
            for c in _targets(ev, N.EVENT_CHARACTERS):
                self.windows.setdefault(c, []).append((float(t0), float(t1), name, ev.GetPath()))

    def timeline(self, char: Sdf.Path) -> tuple[list[str], list[int], list[str]] | None:
        """(units, start frames, patch names) of the segments the writer recorded for a character."""
        if char not in self._timelines:
            cp = self.stage.GetPrimAtPath(char)
            srcs = list(UsdSkel.BindingAPI(cp).GetAnimationSourceRel().GetTargets()) if cp else []
            anim = self.stage.GetPrimAtPath(srcs[0]) if srcs else None
            units = authored(anim, N.SEGMENT_UNITS)
            starts = authored(anim, N.SEGMENT_STARTS)
            patches = authored(anim, N.SEGMENT_PATCHES)
            ok = units is not None and starts is not None and patches is not None
            self._timelines[char] = (list(units), [int(s) for s in starts], list(patches)) if ok else None
        return self._timelines[char]

    def actor(self, patch: Usd.Prim, k: int) -> list[tuple[str, float]] | None:
        """(unit name, start s) in play order of the patch's actor ``k`` (None: no such actor)."""
        key = (patch.GetPath(), k)
        if key not in self._actors:
            actor = patch.GetChild(N.actor_name(k))
            played = played_units(actor) if actor else None
            if played is None:
                self._actors[key] = None
            else:
                prims = [self.stage.GetPrimAtPath(t) for t, _ in played]
                self._actors[key] = [(object_name(p) if p else t.name, st)
                                     for p, (t, st) in zip(prims, played, strict=True)]
        return self._actors[key]


def _event_character_errors(ix: _SceneIndex, event: Usd.Prim, k: int, char: Sdf.Path, patch: Usd.Prim | None,
                            patch_name: str, t0: float, t1: float, hi: float) -> list[V.ValidationError]:
    """Character ``k`` of an event plays its patch actor's units, each at its frame, until the stage ends
    or a later event of that character takes it over (a spatial join replaces its units from there on)."""
    stage, path = ix.stage, event.GetPath()
    tl = ix.timeline(char)
    if tl is None:
        return []  # a foreign scene without the writer's timeline: nothing to compare
    units, starts, labels = tl
    mine = sorted(s for s, p in zip(starts, labels, strict=False) if p == patch_name)
    told = (f"it starts segments of patch {patch_name!r} at frames {mine[:8]}{' ...' if len(mine) > 8 else ''}"
            if mine else f"it starts no segment of patch {patch_name!r}")
    plan = ix.actor(patch, k) if patch is not None else None
    if plan is None:
        # No library to read the patch from: the character's segments labelled with it must start in the window
        # (an event cut by the stage end may not have reached this character's first unit yet).
        if not any(t0 <= s <= t1 for s in mine) and t1 < hi:
            return [_err("EventNotPlayed", stage, path, f"character {char} plays no segment of patch "
                         f"{patch_name!r} in [{t0:g}, {t1:g}]; {told}")]
        return []
    played = set(zip(units, starts, strict=False))
    want = [(u, int(t0 + round(st * ix.fps))) for u, st in plan]
    want = [(u, f) for u, f in want if f <= hi]  # the stage's end clips the rest of the event
    for i, (u, f) in enumerate(want):
        if (u, f) in played:
            continue
        takeover = [w for w in ix.windows.get(char, []) if w[3] != path and t0 <= w[0] <= f]
        if takeover:
            break
        there = [units[j] for j, s in enumerate(starts) if s == f]
        now = f"plays {there[0]} there" if there else "starts nothing there"
        if i == 0:
            return [_err("EventNotPlayed", stage, path, f"character {char} should start {u} at frame {f} (patch "
                         f"{patch_name!r}, actor {k}) but {now}; {told}")]
        return [_err("EventNotPlayed", stage, path, f"character {char} leaves patch {patch_name!r} at frame {f}: "
                     f"{now} instead of {u} (actor {k}), and no other event of it starts in [{t0:g}, {f}]; {told}")]
    return []


def scene_event_errors(stage: Usd.Stage, event: Usd.Prim, index: _SceneIndex | None = None) -> list[V.ValidationError]:
    """An InteractionEvent's rels resolve, its two characters exist and play its patch within its times."""
    ix = index if index is not None else _SceneIndex(stage, [event])
    out: list[V.ValidationError] = []
    path = event.GetPath()
    patch_targets = _targets(event, N.EVENT_PATCH)
    patch = None
    if not patch_targets:
        out.append(_warn("UnlinkedEvent", stage, path, "patch has no target (the scene references no library)"))
    elif len(patch_targets) != 1:
        out.append(_err("BadRelationship", stage, path, f"patch must target one InteractionPatch, has "
                        f"{len(patch_targets)}"))
    else:
        p = stage.GetPrimAtPath(patch_targets[0])
        if not p:
            out.append(_err("MissingTarget", stage, path, f"patch targets missing prim {patch_targets[0]}"))
        elif p.GetTypeName() != S.INTERACTION_PATCH:
            out.append(_err("WrongTargetType", stage, path, f"patch targets {p.GetPath()} of type "
                            f"{p.GetTypeName() or 'none'}, expected {S.INTERACTION_PATCH}"))
        else:
            patch = p
    t0, t1 = authored(event, N.START_TIME), authored(event, N.END_TIME)
    lo, hi = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    if t0 is None or t1 is None or t0 > t1:
        out.append(_err("BadEventTimes", stage, path, f"startTime {t0} / endTime {t1} unset or reversed"))
        t0 = t1 = None
    elif t0 < lo or t1 > hi:
        out.append(_err("BadEventTimes", stage, path, f"times [{t0:g}, {t1:g}] outside the stage's [{lo:g}, {hi:g}]"))
    chars = _targets(event, N.EVENT_CHARACTERS)
    # one scene character per PatchActor of the patch (two to four)
    want = max(2, sum(1 for c in range(1, 5) if patch.GetChild(N.actor_name(c)))) if patch is not None else 2
    if len(chars) != want:
        out.append(_err("BadRelationship", stage, path, f"characters must target {want} characters (one per "
                        f"PatchActor), has {len(chars)}"))
    patch_name = authored(event, N.PATCH_NAME)
    for k, c in enumerate(chars, start=1):
        cp = stage.GetPrimAtPath(c)
        if not cp or cp.GetParent().GetPath() != Sdf.Path(N.CHARACTERS) or not cp.IsA(UsdSkel.Root):
            out.append(_err("MissingTarget", stage, path, f"characters targets {c}, not a SkelRoot under "
                            f"{N.CHARACTERS}"))
            continue
        if patch_name is None or t0 is None or len(chars) != want:
            continue
        out.extend(_event_character_errors(ix, event, k, c, patch, patch_name, float(t0), float(t1), hi))
    return out


def _unclaimed_segment_errors(ix: _SceneIndex, chars: list[Usd.Prim]) -> list[V.ValidationError]:
    """Every segment the writer labelled with a patch starts inside an event of that patch naming the character."""
    out: list[V.ValidationError] = []
    for prim in chars:
        tl = ix.timeline(prim.GetPath())
        if tl is None:
            continue
        wins = ix.windows.get(prim.GetPath(), [])
        bad = [(u, s, p) for u, s, p in zip(*tl, strict=False)
               if p and not any(w[2] == p and w[0] <= s <= w[1] for w in wins)]
        if bad:
            u, s, p = bad[0]
            out.append(_err("SegmentWithoutEvent", stage=ix.stage, path=prim.GetPath(),
                            msg=f"{len(bad)} segment(s) labelled with a patch start outside every event of that "
                            f"patch naming this character (first: {u} at frame {s}, patch {p!r})"))
    return out


def _presence(prim: Usd.Prim, hi: float) -> tuple[float, float]:
    """(first, last) frame a character is visible, from its visibility samples."""
    vis = prim.GetAttribute("visibility")
    first, last = None, hi
    for t in (vis.GetTimeSamples() if vis else []):
        if vis.Get(t) == UsdGeom.Tokens.inherited:
            first = t if first is None else first
        elif first is not None:
            last = t - 1
            break
    if first is None:
        first = hi + 1 if vis and vis.GetTimeSamples() else 0.0
    return float(first), float(last)


def presence_errors(ix: _SceneIndex, chars: list[Usd.Prim]) -> list[V.ValidationError]:
    """Entry, exit and elimination times (events layer) agree with visibility; events fall while present,
    and none starts after the character was knocked out for good."""
    out: list[V.ValidationError] = []
    hi = ix.stage.GetEndTimeCode()
    for prim in chars:
        first, last = _presence(prim, hi)
        entry, leave, down = (authored(prim, n) for n in (N.ENTRY_TIME, N.EXIT_TIME, N.ELIMINATED_TIME))
        path = prim.GetPath()
        if entry is not None and float(entry) != first:
            out.append(_err("PresenceTimes", ix.stage, path, f"entryTime {entry:g} but visible from frame {first:g}"))
        if leave is not None and float(leave) != last:
            out.append(_err("PresenceTimes", ix.stage, path, f"exitTime {leave:g} but visible until frame {last:g}"))
        for t0, _t1, _patch, ev in ix.windows.get(path, []):
            if t0 < first or t0 > last:
                out.append(_err("PresenceTimes", ix.stage, ev, f"starts at {t0:g} while {path.name} is not in the "
                                f"scene (visible {first:g}..{last:g})"))
            elif down is not None and t0 > float(down):
                out.append(_err("PresenceTimes", ix.stage, ev, f"starts at {t0:g}, after {path.name} was knocked "
                                f"out for good at {down:g}"))
    return out


def scene_errors(stage: Usd.Stage) -> list[V.ValidationError]:
    """Scene stage invariants: every character bound, every event consistent with the characters' timelines."""
    root = stage.GetPrimAtPath(N.CHARACTERS)
    if not root:
        return []
    out: list[V.ValidationError] = []
    cache = UsdSkel.Cache()
    clip_layers: dict = {}
    chars = list(root.GetChildren())
    for prim in chars:
        out.extend(scene_character_errors(stage, prim, cache, clip_layers))
    events = [p for p in stage.Traverse() if p.GetTypeName() == S.INTERACTION_EVENT]
    ix = _SceneIndex(stage, events)
    for prim in events:
        out.extend(scene_event_errors(stage, prim, ix))
    out.extend(_unclaimed_segment_errors(ix, [c for c in chars if c.IsA(UsdSkel.Root)]))
    out.extend(presence_errors(ix, [c for c in chars if c.IsA(UsdSkel.Root)]))
    return out


_PROJECT = (*_PROJECT, (SCENE, "Scene stage: characters are bound SkelRoots; events' patch and characters resolve "
                        "and their times agree with the animation.", scene_errors))


# --- hits that land (usdinteract.usd.strikes) ----------------------------------
STRIKES = PREFIX + "HitsLand"


def strike_errors(stage: Usd.Stage) -> list[V.ValidationError]:
    """Info: the share of hit reactions whose blow lands within 0.15 m of the struck bones; a warning below 97 %."""
    from ..patches.strikes import HIT_REACH, LAND_SHARE
    from .strikes import landing_share, patch_strikes, scene_strikes

    scene = bool(stage.GetPrimAtPath(N.CHARACTERS))
    strikes = scene_strikes(stage) if scene else patch_strikes(stage)
    share = landing_share(strikes)
    if share is None:
        return []
    what = "scene's" if scene else "patches'"
    msg = (f"{sum(s.lands for s in strikes)} of the {what} {len(strikes)} hits ({100 * share:.1f} %) land within "
           f"{HIT_REACH:g} m of the struck bones")
    if share >= LAND_SHARE:
        return [V.ValidationError("HitsLand", V.ValidationErrorType.Info, [V.ValidationErrorSite(stage, Sdf.Path("/"))],
                                  msg)]
    worst = sorted((s for s in strikes if not s.lands), key=lambda s: -s.distance)[:3]
    told = "; ".join(f"{s.where} ({s.attack} -> {s.reaction}) {s.distance:.2f} m" for s in worst)
    return [_warn("HitsMiss", stage, "/", f"{msg}, below {100 * LAND_SHARE:g} %: the partner reacts to blows that "
                  f"do not reach; worst: {told}")]


_PROJECT = (*_PROJECT, (STRIKES, "Hit reactions play where the blow reaches: the share of hits within 0.15 m of "
                        "the struck bone at the attack's key frame (warns below 97 %).", strike_errors))


# --- scene skating (usd.scene_quality) -----------------------------------------
SKATING = PREFIX + "SceneSkating"


def skating_errors(stage: Usd.Stage) -> list[V.ValidationError]:
    """A warning when the scene's feet slide more often than SKATING_RATIO times its library's own clips."""
    from .scene_quality import SKATING_RATIO, scene_skating, skating_summary

    m = scene_skating(stage)
    if m is None or m.ratio is None or m.ratio <= SKATING_RATIO:
        return []
    return [_warn("FootSkating", stage, N.CHARACTERS, f"{skating_summary(m)}; more than {SKATING_RATIO:g} times")]


_PROJECT = (*_PROJECT, (SKATING, "Composed scene: feet on the ground slide at most 1.1 times as often as in the "
                        "library's own clips (warns above).", skating_errors))
