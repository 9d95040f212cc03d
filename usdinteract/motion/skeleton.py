"""Skeleton topology, rest pose and semantic joint roles."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .roles import ROLES, infer_roles

__all__ = ["ROLES", "Skeleton", "infer_roles"]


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
            self.roles = infer_roles(self.joint_names, self.parents, self.offsets)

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

    def same_body(self, other: Skeleton, tol: float = 1e-4) -> bool:
        """Same joints, hierarchy and bone lengths below the hips: one actor's skeleton.

        The hips' own offset (and its ancestors') is where a take put the
        root, not a bone: BVH headers of one rig differ there (the Bandai set
        has four).
        """
        if self.joint_names != other.joint_names or not np.array_equal(self.parents, other.parents):
            return False
        hips = self.roles.get("hips", 0)
        below = np.array([hips in self._ancestors(j) for j in range(self.num_joints)], dtype=bool)
        a = np.linalg.norm(self.offsets[below], axis=1)
        b = np.linalg.norm(other.offsets[below], axis=1)
        return bool(np.allclose(a, b, atol=tol))

    def _ancestors(self, j: int) -> list[int]:
        out = []
        p = int(self.parents[j])
        while p >= 0:
            out.append(p)
            p = int(self.parents[p])
        return out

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
