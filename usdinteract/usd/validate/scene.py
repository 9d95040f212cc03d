"""Rules for scene stages: characters bound, events consistent with the characters' timelines, presence."""

from __future__ import annotations

from pxr import Sdf, Usd, UsdGeom, UsdSkel
from pxr import UsdValidation as V

from .. import names as N
from .. import schema as S
from ..patches_io import played_units
from ..stage import authored, object_name
from .findings import PREFIX, _err, _targets, _warn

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



def _same_times(times: dict[str, tuple]) -> bool:
    """Are translations, rotations and scales authored at the same times (scales may be constant instead: a
    default value, no samples, as the scene writer's identity scales)?"""
    return len({t for n, t in times.items() if t or n != "scales"}) == 1


def _sample_sites(anim: Usd.Prim, clip_layers: dict) -> list[tuple[str, bool | None]]:
    """(where, whether its joint samples agree in time: :func:`_same_times`) for every layer that can hold
    ``anim``'s joint samples.

    The anchoring prim stack plus, when the prim is sequenced by value clips,
    each clip asset at its clip prim path (opened once per asset and path, so
    a crowd sharing one units layer costs one read). Comparing per layer is
    what the rule means ("authored with the same time samples") and avoids
    ``UsdAttribute.GetTimeSamples``, which expands every clip's samples into
    scene time (seconds per character on long shots). The verdict is cached
    with the asset, as hashing a tile's units layer's sample times again for
    each of its characters took 20 ms a character. ``None``: a clip asset
    that does not open.
    """
    out: list[tuple[str, bool | None]] = []
    for spec in anim.GetPrimStack():
        layer = spec.layer
        times = {n: tuple(layer.ListTimeSamplesForPath(spec.path.AppendProperty(n))) for n in _SAMPLED}
        if any(times.values()):
            out.append((f"{layer.identifier}<{spec.path}>", _same_times(times)))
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
                clip_layers[key] = None if layer is None else _same_times({
                    n: tuple(layer.ListTimeSamplesForPath(path.AppendProperty(n))) for n in _SAMPLED})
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
        for where, agree in sites:
            if agree is None:
                out.append(_err("AnimationSamples", stage, srcs[0], f"value clip {where} cannot be opened"))
            elif not agree:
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


