"""Rules for connectivity tables: every stored entry re-checked against the builder's rules."""

from __future__ import annotations

from pxr import Usd
from pxr import UsdValidation as V

from ...errors import UsdInteractError
from .. import names as N
from .. import schema as S
from ..stage import authored, object_name
from .findings import PREFIX, _err, _targets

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

    from ...connect.logic import (
        GROUP_SPATIAL_CASE,
        GROUP_TEMPORAL_CASE,
        SPATIAL_SHARED,
        TEMPORAL_MAP,
        spatial_map,
    )
    from ..connectivity_io import stale_reason, table_from_prim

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

