"""Semantic joint roles: from joint names (studio conventions), from topology and pose, or from a map file.

Roles are what the later stages need of a skeleton (heading, torso capsule,
effectors): ``hips spine chest neck head``, and per side ``l_``/``r_``
``shoulder`` (upper arm) ``elbow`` (forearm) ``hand hip`` (thigh) ``knee foot toe``.

:func:`infer_roles` reads the names first. It knows the conventions studios
export: Mixamo (``mixamorig:LeftUpLeg``), Unreal mannequin (``thigh_l``,
``calf_l``, ``spine_01``), Character Creator / iClone (``CC_Base_L_Thigh``),
MotionBuilder / HumanIK and Unity (``LeftUpLeg``, ``LeftUpperArm``), 3ds Max
Biped (``Bip01 L Thigh``), SMPL (``left_hip``, ``L_Ankle``), Rigify
(``DEF-thigh.L``, ``DEF-spine.003``), VRoid (``J_Bip_L_UpperArm``),
AdvancedSkeleton (``Hip_R``, ``Spine1_M``), Kinect (``KneeLeft``), CMU and
Bandai.
Roles the names leave open come from the skeleton's shape alone
(:func:`roles_from_topology`): short leaf chains (fingers, toes, face, twist
helpers) are pruned until five limbs remain, the three that branch off
together are two arms and the neck, the other two are legs; knee and elbow
are where the two longest bones of a limb meet; left and right come from a
pose (the rest offsets, or frames of the take): with ``up`` from the hips to
the head and ``forward`` the way the toes point, left is ``up x forward``
(the library's convention: facing +Z, left is +X).

A role map file (``--roles FILE``, TOML) overrides any of them::

    hips = "CC_Base_Hip"
    l_hand = ["CC_Base_L_Hand", "hand_l"]   # first name the skeleton has wins
"""

from __future__ import annotations

import difflib
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import UsdInteractError

ROLES = (
    "hips", "spine", "chest", "neck", "head",
    "l_shoulder", "l_elbow", "l_hand", "r_shoulder", "r_elbow", "r_hand",
    "l_hip", "l_knee", "l_foot", "l_toe", "r_hip", "r_knee", "r_foot", "r_toe",
)
# roles the later stages reach by walking down from the hips (heights, rest pose)
_BELOW_HIPS = ("spine", "chest", "neck", "head", "l_hand", "r_hand", "l_foot", "r_foot")
_ARM = ("shoulder", "elbow", "hand")
_LEG = ("hip", "knee", "foot", "toe")

# --- names -------------------------------------------------------------------
# namespaces and DAG paths ("mixamorig:", "rig|"), then studio prefixes, repeatedly; USD joint names cannot hold
# ':', so a Mixamo rig exported to USD says "mixamorig_LeftArm"
_NAMESPACE = re.compile(r"^.*[:|]")
_PREFIX = re.compile(r"^(mixamorig\d*_|cc_base_|rl_|bip\d*[ _]|def[-_.]|org[-_.]|mch[-_.]|joint_|jnt_|j_)")
_SUFFIX = re.compile(r"([_.](jnt|joint|jt|bind|bnd))$")
_SEPARATORS = re.compile(r"[_.\- ]+")
_CENTRE_TOKEN = re.compile(r"(^|[_. \-])[cm]($|[_. \-])")
_LIMB = r"(upperarm|lowerarm|forearm|arm|hand|wrist|shoulder|elbow|upleg|upperleg|lowerleg|thigh|leg|shin|knee|foot|ankle|toe)"
_SIDED = {
    "shoulder": re.compile(r"upperarm|arm|humerus|shoulder"),
    "elbow": re.compile(r"lowerarm|forearm|radius|elbow"),
    "hand": re.compile(r"hand|wrist"),
    "hip": re.compile(r"upleg|upperleg|thigh|femur|hip"),
    "knee": re.compile(r"leg|lowerleg|shin|calf|tibia|knee"),
    "foot": re.compile(r"foot|ankle"),
    "toe": re.compile(r"toes?|toebase|ball|toe0"),
}
_HIPS = re.compile(r"hips?|pelvis|roothips?|spinebase")
_SPINE = re.compile(r"spine\d*|spine(mid|upper|lower|shoulder)|abdomen\d*|lowerback|upperback|waist|torso"
                    r"|chest\d*|upperchest|thorax")
_NECK = re.compile(r"neck\d*|lowerneck|upperneck|necktwist\d*")
_HEAD = re.compile(r"head")


def name_parts(name: str) -> tuple[str, str | None]:
    """('mixamorig:LeftForeArm' | 'CC_Base_L_Forearm' | 'lowerarm_l' | 'DEF-forearm.L') -> ('forearm', 'l').

    The base is lower case without separators; the side is 'l', 'r' or None.
    """
    n = _NAMESPACE.sub("", name.strip().lower())
    while (m := _PREFIX.match(n)) and m.end() < len(n):
        n = n[m.end():]
    n = _SUFFIX.sub("", n)
    side: str | None = None
    for s, word in (("l", "left"), ("r", "right")):
        if word in n:
            n, side = n.replace(word, " "), s
            break
    if side is None:
        for s in ("l", "r"):
            sep = r"(^|[_. \-])" + s + r"($|[_. \-])"
            if re.search(sep, n):
                n, side = re.sub(sep, " ", n), s
                break
    if side is None and n[:1] in ("l", "r") and re.fullmatch(_LIMB + r"\d*", n[1:]):
        n, side = n[1:], n[0]
    elif side is None and n[-1:] in ("l", "r") and re.fullmatch(_LIMB, n[:-1]):
        n, side = n[:-1], n[-1]
    elif side is None:
        n = _CENTRE_TOKEN.sub(" ", n)  # VRoid's J_Bip_C_Spine, AdvancedSkeleton's Spine1_M
    return _SEPARATORS.sub("", n), side


def _ancestors(parents: np.ndarray, j: int) -> list[int]:
    out = []
    p = int(parents[j])
    while p >= 0:
        out.append(p)
        p = int(parents[p])
    return out


def _is_ancestor(parents: np.ndarray, a: int, j: int) -> bool:
    """Whether ``a`` is a proper ancestor of ``j``."""
    return a in _ancestors(parents, j)


def roles_from_names(names: Sequence[str], parents: np.ndarray) -> dict[str, int]:
    """Roles the joint names tell (no fallbacks; see the module docstring for the conventions)."""
    parents = np.asarray(parents, dtype=np.int64)
    sided: dict[str, list[int]] = {}
    hips_c, spine_c, neck_c, head_c = [], [], [], []
    for j, name in enumerate(names):
        base, side = name_parts(name)
        if side is None:
            for pat, bucket in ((_HIPS, hips_c), (_SPINE, spine_c), (_NECK, neck_c), (_HEAD, head_c)):
                if pat.fullmatch(base):
                    bucket.append(j)
                    break
            continue
        for role, pat in _SIDED.items():
            if pat.fullmatch(base):
                sided.setdefault(f"{side}_{role}", []).append(j)
                break
    roles: dict[str, int] = {}
    for key, js in sided.items():
        # a clavicle named 'shoulder' (Mixamo, Bandai) sits above the upper arm: the deeper one wins;
        # SMPL's wrist/hand and ankle/foot pairs: the first is the joint, the ankle's child the toe
        roles[key] = js[-1] if key.endswith("_shoulder") else js[0]
    for side in ("l", "r"):
        feet = sided.get(f"{side}_foot", [])
        if f"{side}_toe" not in roles and len(feet) > 1 and _is_ancestor(parents, feet[0], feet[1]):
            roles[f"{side}_toe"] = feet[1]
    if hips_c:
        roles["hips"] = hips_c[0]
    elif "l_hip" in roles and "r_hip" in roles:
        # Rigify's hips bone is plain 'spine': the joint the thighs hang from
        common = set(_ancestors(parents, roles["l_hip"])) & set(_ancestors(parents, roles["r_hip"]))
        if common:
            roles["hips"] = max(common)
    hips = roles.get("hips")
    if hips is not None:
        # spine joints are below the hips, never the hips or above them
        above = set(_ancestors(parents, hips)) | {hips}
        spine_c = [j for j in spine_c if j not in above]
    if spine_c:
        roles["spine"] = spine_c[0]
        arms = [roles[k] for k in ("l_shoulder", "r_shoulder") if k in roles]
        carrying = [j for j in spine_c if any(_is_ancestor(parents, j, a) for a in arms)]
        roles["chest"] = carrying[-1] if carrying else spine_c[-1]
        # Rigify numbers neck and head as spine.004 .. spine.006: spine joints above the chest
        upper = [j for j in spine_c if _is_ancestor(parents, roles["chest"], j)]
        if upper and not neck_c:
            neck_c = upper[:1]
            if not head_c and len(upper) > 1:
                head_c = upper[-1:]
    if neck_c:
        roles["neck"] = neck_c[0]
    if head_c:
        roles["head"] = head_c[0]
    return roles


# --- topology and pose ------------------------------------------------------
def _leaf_chains(parents: np.ndarray, lengths: np.ndarray, alive: np.ndarray) -> list[list[int]]:
    """Each alive leaf's chain, leaf first, up to (not including) the nearest branching ancestor."""
    nchild = np.bincount(parents[alive & (parents >= 0)], minlength=len(parents))
    chains = []
    for leaf in np.nonzero(alive & (nchild == 0))[0]:
        chain = [int(leaf)]
        p = int(parents[leaf])
        while p >= 0 and nchild[p] == 1:
            chain.append(p)
            p = int(parents[p])
        if p < 0:
            return []  # the whole tree is one chain
        chains.append(chain)
    return chains


def _five_limbs(parents: np.ndarray, lengths: np.ndarray) -> tuple[list[int], set[int]] | None:
    """Leaves of the five limbs (head, hands, feet), shortest leaf chains pruned first, and the trimmed joints.

    A trimmed joint lost a pruned chain (fingers off a hand, eyes and jaw off a
    head); the last of its twigs then runs on from it as part of the limb.
    """
    alive = np.ones(len(parents), dtype=bool)
    trimmed: set[int] = set()
    while True:
        chains = _leaf_chains(parents, lengths, alive)
        if len(chains) <= 5:
            break
        shortest = min(chains, key=lambda c: (float(lengths[c].sum()), c[0]))
        alive[shortest] = False
        trimmed.add(int(parents[shortest[-1]]))
    if len(chains) != 5:
        return None
    return sorted(c[0] for c in chains), trimmed


def _path_down(parents: np.ndarray, top: int, leaf: int) -> list[int]:
    """Joints from below ``top`` down to ``leaf``, top first."""
    path = [leaf]
    while path[-1] != top:
        path.append(int(parents[path[-1]]))
    return path[-2::-1]


def _limb_joints(chain: list[int], lengths: np.ndarray) -> list[int] | None:
    """(root, middle, end[, tip]) of a limb chain: middle and end close its two longest consecutive bones."""
    if len(chain) < 3:
        return None
    pair = [float(lengths[chain[i]] + lengths[chain[i + 1]]) for i in range(1, len(chain) - 1)]
    i = 1 + int(np.argmax(pair))
    return chain[i - 1: i + 3]


def _side_sign(pos: np.ndarray, a: int, b: int, up: np.ndarray, fwd: np.ndarray) -> float:
    """> 0 when joint ``a`` is on the character's left of ``b`` (left = up x forward), summed over poses."""
    left = np.cross(up, fwd)
    return float(np.sum((pos[:, a] - pos[:, b]) * left))


def roles_from_topology(
    parents: np.ndarray, offsets: np.ndarray | None = None, positions: np.ndarray | None = None
) -> dict[str, int]:
    """Roles from the hierarchy's shape and a pose, for skeletons whose names say nothing.

    ``offsets`` (J, 3) give the bone lengths (unit lengths without them);
    ``positions`` are world joint positions of one pose (J, 3) or several
    (F, J, 3) used to tell left from right, by default the pose the offsets
    make with zero rotations. Returns {} when the skeleton is not a
    five-limbed humanoid.
    """
    parents = np.asarray(parents, dtype=np.int64)
    nj = len(parents)
    lengths = np.ones(nj) if offsets is None else np.linalg.norm(np.asarray(offsets, float).reshape(nj, 3), axis=1)
    limbs5 = _five_limbs(parents, lengths)
    if limbs5 is None:
        return {}
    leaves, trimmed = limbs5
    anc = {leaf: set(_ancestors(parents, leaf)) for leaf in leaves}
    # the deepest joint above exactly three limbs: arms and neck branch off there
    upper = None
    for j in range(nj):
        below = [leaf for leaf in leaves if j in anc[leaf]]
        if len(below) == 3:
            upper = (j, below)
    if upper is None:
        return {}
    fork, three = upper
    legs = [leaf for leaf in leaves if leaf not in three]

    def lca(a: int, b: int) -> int:
        common = (anc[a] | {a}) & (anc[b] | {b})
        return max(common) if common else -1

    def length(top: int, leaf: int) -> float:
        return float(lengths[_path_down(parents, top, leaf)].sum())

    # the two arms are the most alike of the three (length, joint count); the neck is the odd one
    pairs = [(three[i], three[k]) for i in range(3) for k in range(i + 1, 3)]

    def unlike(p: tuple[int, int]) -> float:
        top = lca(*p)
        la, lb = length(top, p[0]), length(top, p[1])
        na, nb = len(_path_down(parents, top, p[0])), len(_path_down(parents, top, p[1]))
        return abs(la - lb) / max(la, lb, 1e-9) + 0.1 * abs(na - nb)

    arms = min(pairs, key=unlike)
    head = next(leaf for leaf in three if leaf not in arms)
    chest = lca(*arms)
    leg_top = lca(*legs)
    hips = max(set(anc[legs[0]]) & (anc[head] | {head}) & (anc[arms[0]] | {arms[0]}), default=-1)
    if chest < 0 or leg_top < 0 or hips < 0:
        return {}
    spine_path = _path_down(parents, hips, chest)
    neck_path = _path_down(parents, chest, head)
    # the head is where the face hung (eyes, jaw: trimmed), else the end of the neck chain
    head_joint = next((j for j in reversed(neck_path) if j in trimmed), head)
    roles: dict[str, int] = {"hips": hips, "spine": spine_path[0], "chest": chest, "head": head_joint}
    if neck_path.index(head_joint) > 0:
        roles["neck"] = neck_path[0]
    limbs: dict[str, tuple[list[int] | None, list[int] | None]] = {
        "arm": tuple(_limb_joints(_path_down(parents, chest, a), lengths) for a in arms),
        "leg": tuple(_limb_joints(_path_down(parents, leg_top, g), lengths) for g in legs),
    }
    if positions is None:
        pos = np.zeros((1, nj, 3))
        off = np.zeros((nj, 3)) if offsets is None else np.asarray(offsets, float).reshape(nj, 3)
        for j in range(nj):
            pos[0, j] = off[j] + (pos[0, parents[j]] if parents[j] >= 0 else 0.0)
    else:
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, nj, 3)
    up = pos[:, head] - pos[:, hips]
    up /= np.maximum(np.linalg.norm(up, axis=-1, keepdims=True), 1e-12)
    fwd = np.zeros_like(up)
    legs_found = [c for c in limbs["leg"] if c is not None]
    for c in legs_found:
        # toes point forward; without toes a bent knee does
        fwd += pos[:, c[3]] - pos[:, c[2]] if len(c) > 3 else pos[:, c[1]] - 0.5 * (pos[:, c[0]] + pos[:, c[2]])
    fwd -= np.sum(fwd * up, axis=-1, keepdims=True) * up
    scale = max(float(np.median(np.linalg.norm(pos[:, head] - pos[:, hips], axis=-1))), 1e-9)
    if float(np.linalg.norm(fwd, axis=-1).mean()) < 0.02 * scale:
        # nothing points anywhere (straight legs, no toes): the library's convention, facing +Z
        fwd = np.array([0.0, 0.0, 1.0]) - up[..., 2:3] * up
    for kind, names in (("arm", _ARM), ("leg", _LEG)):
        a, b = limbs[kind]
        if a is None or b is None:
            continue
        if _side_sign(pos, a[0], b[0], up, fwd) < 0:
            a, b = b, a
        for side, joints in (("l", a), ("r", b)):
            for role, j in zip(names, joints, strict=False):
                roles[f"{side}_{role}"] = j
    return roles


def infer_roles(
    names: Sequence[str],
    parents: np.ndarray,
    offsets: np.ndarray | None = None,
    positions: np.ndarray | None = None,
) -> dict[str, int]:
    """Semantic roles of a skeleton's joints: names first, then topology and pose for what they leave open.

    ``offsets`` (J, 3) and ``positions`` (world positions (J, 3) or
    (F, J, 3) of poses of the skeleton, the rest offsets' zero pose by
    default) feed :func:`roles_from_topology`. Topology never overrides a
    named role nor reuses a named joint; a limb whose joints the names
    already give other roles is left to the names, and left/right follow the
    names where they tell a side.
    """
    parents = np.asarray(parents, dtype=np.int64)
    roles = roles_from_names(names, parents)
    if not all(r in roles for r in ROLES):
        topo = roles_from_topology(parents, offsets, positions)
        by_joint = {j: r for r, j in roles.items()}
        for names_of in (_ARM, _LEG):
            keys = [f"{s}_{n}" for s in "lr" for n in names_of]
            limb = {topo[k]: k for k in keys if k in topo}
            named = {j: by_joint[j] for j in limb if j in by_joint}
            if any(r[2:] != limb[j][2:] for j, r in named.items()):
                for k in keys:
                    topo.pop(k, None)  # the names read this limb otherwise: trust them
            elif any(r[:2] != limb[j][:2] for j, r in named.items()):
                # the names tell this limb's side: the pose's reading was mirrored
                present = [k for k in keys if k in topo]
                topo.update({("r" if k[0] == "l" else "l") + k[1:]: topo.pop(k) for k in present})
        used = set(roles.values())
        for role in ROLES:
            if role not in roles and role in topo and topo[role] not in used:
                roles[role] = topo[role]
                used.add(topo[role])
    if "hips" not in roles:
        roles["hips"] = 0
    below = [roles[r] for r in _BELOW_HIPS if r in roles]
    if any(not _is_ancestor(parents, roles["hips"], j) for j in below):
        # a 'pelvis' carrying only the legs (its spine hangs off the root): the hips are where both meet
        common = set(_ancestors(parents, roles["hips"])) | {roles["hips"]}
        for j in below:
            common &= set(_ancestors(parents, j))
        roles["hips"] = max(common) if common else 0
    if "chest" not in roles and "spine" in roles:
        roles["chest"] = roles["spine"]
    # one order for every rig (the ROLES order): where two roles share a joint, 'spine' comes first
    return {r: roles[r] for r in ROLES if r in roles}


# --- role map files -----------------------------------------------------------
@dataclass
class RoleMap:
    """A parsed role map file: role -> joint names to try in order, and the line of each entry."""

    path: Path
    names: dict[str, list[str]] = field(default_factory=dict)
    lines: dict[str, int] = field(default_factory=dict)

    def resolve(self, joint_names: Sequence[str], where: str | Path | None = None) -> dict[str, int]:
        """{role: joint index} for ``joint_names``; a name that is not there is an error naming file, line and role."""
        out: dict[str, int] = {}
        index = {n: i for i, n in enumerate(joint_names)}
        for role, cands in self.names.items():
            j = next((index[n] for n in cands if n in index), None)
            if j is None:
                close = difflib.get_close_matches(cands[0], list(joint_names), n=4, cutoff=0.5)
                hint = f"; close: {', '.join(close)}" if close else f"; joints: {', '.join(list(joint_names)[:12])}"
                hint += " ..." if not close and len(joint_names) > 12 else ""
                shown = cands[0] if len(cands) == 1 else " / ".join(cands)
                src = f" in {where}" if where is not None else ""
                raise UsdInteractError(f"role {role}: no joint {shown!r}{src}{hint}", where=self.path,
                                       line=self.lines.get(role))
            out[role] = j
        return out


def read_role_map(path: str | Path) -> RoleMap:
    """Parse a role map TOML file (``role = "joint"`` or ``role = ["joint", "alternative", ...]``)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        why = e.strerror if isinstance(e, OSError) else "not UTF-8 text"
        raise UsdInteractError(f"cannot read role map: {why}", where=path) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        m = re.search(r"line (\d+)", str(e))
        msg = re.sub(r"\s*\(at (line \d+, column \d+|end of document)\)", "", str(e))
        raise UsdInteractError(f"invalid TOML: {msg}", where=path,
                               line=int(m.group(1)) if m else max(1, len(text.splitlines()))) from None
    lines: dict[str, int] = {}
    for n, line in enumerate(text.splitlines(), start=1):
        if m := re.match(r"^\s*\"?([A-Za-z0-9_\-]+)\"?\s*=", line):
            lines.setdefault(m.group(1), n)
    if isinstance(data.get("roles"), dict) and len(data) == 1:
        data = data["roles"]  # a [roles] table is accepted too
    rm = RoleMap(path=path, lines=lines)
    for role, value in data.items():
        line = lines.get(role)
        if role not in ROLES:
            close = difflib.get_close_matches(role, ROLES, n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else f" (roles: {', '.join(ROLES)})"
            raise UsdInteractError(f"unknown role {role!r}{hint}", where=path, line=line)
        cands = [value] if isinstance(value, str) else value
        if not isinstance(cands, list) or not cands or not all(isinstance(c, str) and c for c in cands):
            raise UsdInteractError(f"role {role}: expected a joint name or a list of joint names, got {value!r}",
                                   where=path, line=line)
        rm.names[role] = list(cands)
    return rm


# (upper, lower) roles: the later stages walk these chains (heights, rest pose, effectors)
_BELOW = [("hips", r) for r in _BELOW_HIPS] + [
    (f"{s}_{a}", f"{s}_{b}") for s in "lr"
    for a, b in (("shoulder", "elbow"), ("elbow", "hand"), ("hip", "knee"), ("knee", "foot"), ("foot", "toe"))
]


def apply_role_map(
    roles: dict[str, int],
    joint_names: Sequence[str],
    parents: np.ndarray,
    role_map: RoleMap | None,
    where: str | Path | None = None,
) -> dict[str, int]:
    """``roles`` with the map's entries in force (errors name the map file, line and role).

    An inferred role on a joint the map gives another role is dropped; a
    mapped role must keep the chains whole (hands, feet and head below the
    hips, elbow below shoulder, knee below hip, ...).
    """
    if role_map is None:
        return dict(roles)
    parents = np.asarray(parents, dtype=np.int64)
    forced = role_map.resolve(joint_names, where)
    taken = set(forced.values())
    out = {r: j for r, j in roles.items() if r not in forced and j not in taken}
    out.update(forced)
    if "hips" not in out:
        out["hips"] = 0
    for upper, lower in _BELOW:
        if upper in out and lower in out and (upper in forced or lower in forced) \
                and not _is_ancestor(parents, out[upper], out[lower]):
            bad = lower if lower in forced else upper
            raise UsdInteractError(
                f"role {lower} = {joint_names[out[lower]]!r} is not below {upper} = {joint_names[out[upper]]!r}"
                + (f" in {where}" if where is not None else ""),
                where=role_map.path, line=role_map.lines.get(bad))
    return {r: out[r] for r in ROLES if r in out}


def roles_from_motion(skeleton, rotations: np.ndarray, translations: np.ndarray, max_frames: int = 32) -> dict[str, int]:
    """:func:`infer_roles` of ``skeleton`` with left and right read from up to ``max_frames`` frames of a take.

    For rigs whose zero pose says nothing (every bone along one axis, as in
    the Bandai set): the frames are real poses, where toes point forward.
    """
    from .fk import forward_kinematics  # fk imports the skeleton module, which imports this one

    nf = len(rotations)
    if nf == 0:
        return infer_roles(skeleton.joint_names, skeleton.parents, skeleton.offsets)
    idx = np.unique(np.linspace(0, nf - 1, min(nf, max_frames)).round().astype(np.int64))
    _, pos = forward_kinematics(skeleton, rotations[idx], translations[idx])
    return infer_roles(skeleton.joint_names, skeleton.parents, skeleton.offsets, positions=pos)
