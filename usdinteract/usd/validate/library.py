"""Rules for library stages: layer metadata, schema types, the action graph and units, interaction patches."""

from __future__ import annotations

from pxr import Sdf, Usd, UsdSkel
from pxr import UsdValidation as V

from ...errors import UsdInteractError
from .. import names as N
from .. import schema as S
from .findings import PREFIX, _check_target, _err, _layer_err, _sample_range, _targets

LAYER_METADATA = PREFIX + "LayerMetadata"
SCHEMA_TYPES = PREFIX + "SchemaTypes"
LIBRARY = PREFIX + "LibraryInvariants"
PATCHES = PREFIX + "PatchInvariants"
LIBRARY_GRAPH = PREFIX + "LibraryGraph"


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
    from ...actions.diagnose import library_findings
    from ..library_io import read_library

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

