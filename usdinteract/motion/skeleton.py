"""Skeleton topology, rest pose and semantic joint roles."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

# Semantic roles the later stages need (heading, torso capsule, effectors).
ROLES = (
    "hips", "spine", "chest", "neck", "head",
    "l_shoulder", "l_elbow", "l_hand", "r_shoulder", "r_elbow", "r_hand",
    "l_hip", "l_knee", "l_foot", "l_toe", "r_hip", "r_knee", "r_foot", "r_toe",
)

# (role, name regex without side, side) in priority order; first match wins.
_ROLE_PATTERNS: list[tuple[str, str]] = [
    ("hips", r"^(hips?|pelvis|root_?hips?)$"),
    ("spine", r"^(spine|spine0|abdomen|lowerback|torso)$"),
    ("chest", r"^(chest|spine1|spine2|spine3|upperchest|thorax|upperback)$"),
    ("neck", r"^(neck|neck1|lowerneck)$"),
    ("head", r"^(head)$"),
    ("shoulder", r"^(upperarm|arm|humerus|shoulder)$"),
    ("elbow", r"^(lowerarm|forearm|radius|elbow)$"),
    ("hand", r"^(hand|wrist)$"),
    ("hip", r"^(upleg|upperleg|thigh|femur|hip)$"),
    ("knee", r"^(leg|lowerleg|shin|calf|tibia|knee)$"),
    ("foot", r"^(foot|ankle)$"),
    ("toe", r"^(toes?|toebase|toe_?base|ball)$"),
]


_LIMB = r"(upperarm|lowerarm|forearm|arm|hand|wrist|shoulder|elbow|upleg|upperleg|thigh|leg|shin|knee|foot|ankle|toe)"


def _strip_side(name: str) -> tuple[str, str | None]:
    """('Hand_L' | 'LeftHand' | 'l_hand' | 'lHand') -> ('hand', 'l')."""
    n = re.sub(r"^(mixamorig:|bip0?1[ _]|joint_|j_|def[-_])", "", name.lower())
    for side, word in (("l", "left"), ("r", "right")):
        if word in n:
            return n.replace(word, "").strip("_. -"), side
    for side in ("l", "r"):
        sep = r"(^|[_. \-])" + side + r"($|[_. \-])"
        if re.search(sep, n):
            return re.sub(sep, "", n).strip("_. -"), side
    if n[:1] in ("l", "r") and re.match(_LIMB, n[1:]):
        return n[1:], n[0]
    return n, None


def infer_roles(names: list[str], parents: np.ndarray) -> dict[str, int]:
    """Guess semantic roles from joint names (BVH, Mixamo, CMU, Bandai styles).

    The arm chain's first joint named 'shoulder' is a clavicle in many rigs; when
    both a 'shoulder' and an 'upperarm/arm' exist on a side, the latter wins.
    """
    roles: dict[str, int] = {}
    cands: dict[str, list[int]] = {}
    for j, name in enumerate(names):
        base, side = _strip_side(name)
        for role, pat in _ROLE_PATTERNS:
            if re.match(pat, base):
                key = role if role in ("hips", "spine", "chest", "neck", "head") else f"{side}_{role}" if side else None
                if key:
                    cands.setdefault(key, []).append(j)
                break
    for key, js in cands.items():
        if key.endswith("_shoulder") and len(js) > 1:
            # clavicle + upper arm: the deeper one is the upper arm
            roles[key] = js[-1]
        elif key in ("spine", "neck"):
            roles[key] = js[0]
        elif key == "chest":
            roles[key] = js[-1]
        else:
            roles[key] = js[0]
    if "hips" not in roles:
        roles["hips"] = 0
    if "chest" not in roles and "spine" in roles:
        roles["chest"] = roles["spine"]
    return roles


@dataclass
class Skeleton:
    """A joint hierarchy, parents first, with offsets in metres.

    ``offsets`` are the local translations of each joint from its parent (BVH
    OFFSET), ``rest_rotations`` the local rotations (x, y, z, w) of a standing
    reference pose used as the UsdSkel rest/bind pose: for sources whose zero
    rotations are not a standing pose (the Bandai set lies sideways) this is a
    real standing frame, not identity. ``end_sites`` maps a joint index to the
    offset of its BVH End Site.
    """

    joint_names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    rest_rotations: np.ndarray | None = None
    rest_translations: np.ndarray | None = None
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)
    roles: dict[str, int] = field(default_factory=dict)
    name: str = "skeleton"

    def __post_init__(self) -> None:
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.offsets = np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3)
        n = len(self.joint_names)
        if self.parents.shape != (n,) or self.offsets.shape != (n, 3):
            raise ValueError("parents/offsets do not match the joint count")
        if np.any(self.parents >= np.arange(n)):
            raise ValueError("joints must be listed parents first")
        if self.rest_rotations is None:
            self.rest_rotations = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
        if self.rest_translations is None:
            self.rest_translations = self.offsets.copy()
        if not self.roles:
            self.roles = infer_roles(self.joint_names, self.parents)

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def index(self, name_or_role: str) -> int:
        """Joint index by exact joint name or by semantic role."""
        if name_or_role in self.roles:
            return self.roles[name_or_role]
        try:
            return self.joint_names.index(name_or_role)
        except ValueError:
            raise KeyError(
                f"no joint or role {name_or_role!r}; joints: {', '.join(self.joint_names)}"
            ) from None

    def joint_paths(self) -> list[str]:
        """UsdSkel joint paths ('Hips/Spine/Chest'), parents first."""
        paths: list[str] = []
        for j, name in enumerate(self.joint_names):
            p = self.parents[j]
            paths.append(name if p < 0 else f"{paths[p]}/{name}")
        return paths

    def children(self, j: int) -> list[int]:
        return [int(c) for c in np.nonzero(self.parents == j)[0]]

    def chain_length(self, a: int, b: int) -> float:
        """Sum of bone lengths from joint ``b`` up to its ancestor ``a``."""
        total = 0.0
        j = b
        while j != a:
            if j < 0:
                raise ValueError(f"joint {a} is not an ancestor of {b}")
            total += float(np.linalg.norm(self.offsets[j]))
            j = int(self.parents[j])
        return total

    def standing_height(self) -> float:
        """Orientation-free height estimate: hips->head chain plus hips->foot chain.

        Works whatever the zero-rotation pose looks like, so it can detect units
        before any rotation is applied.
        """
        hips = self.roles.get("hips", 0)
        head = self.roles.get("head")
        foot = self.roles.get("l_foot", self.roles.get("r_foot"))
        if head is None or foot is None:
            ext = np.ptp(_rest_positions_zero(self), axis=0)
            return float(ext.max())
        up = self.chain_length(hips, head)
        down = self.chain_length(hips, foot)
        return up + down

    def scaled(self, factor: float) -> Skeleton:
        """A copy with every length multiplied by ``factor``."""
        return Skeleton(
            joint_names=list(self.joint_names),
            parents=self.parents.copy(),
            offsets=self.offsets * factor,
            rest_rotations=self.rest_rotations.copy(),
            rest_translations=self.rest_translations * factor,
            end_sites={k: v * factor for k, v in self.end_sites.items()},
            roles=dict(self.roles),
            name=self.name,
        )

    def same_topology(self, other: Skeleton, tol: float = 1e-4) -> bool:
        return (
            self.joint_names == other.joint_names
            and np.array_equal(self.parents, other.parents)
            and np.allclose(np.linalg.norm(self.offsets, axis=1), np.linalg.norm(other.offsets, axis=1), atol=tol)
        )


def _rest_positions_zero(skel: Skeleton) -> np.ndarray:
    pos = np.zeros((skel.num_joints, 3))
    for j in range(skel.num_joints):
        p = skel.parents[j]
        pos[j] = skel.offsets[j] + (pos[p] if p >= 0 else 0.0)
    return pos
