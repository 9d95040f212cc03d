"""Which target joint plays which source joint: the roles both skeletons have."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import UsdInteractError
from ..motion.roles import ROLES
from ..motion.skeleton import Skeleton

REQUIRED_ROLES = ("hips", "head", "l_shoulder", "l_elbow", "l_hand", "r_shoulder", "r_elbow", "r_hand",
                  "l_hip", "l_knee", "l_foot", "r_hip", "r_knee", "r_foot")
"""Roles a skeleton needs to be retargeted: the torso line and both two-bone chains of each limb."""


@dataclass(frozen=True)
class JointMap:
    """Role -> (source joint, target joint) for every role both skeletons have, in ``ROLES`` order, then
    ``l_clavicle`` / ``r_clavicle`` (the joints above the upper arms) where both rigs have one.

    A joint takes at most one role on each side (where two roles share a
    joint, e.g. a rig whose chest is its spine, the first one keeps it).
    Target joints outside the map (fingers, twist, face, clavicles) stay at
    their rest pose relative to their parent.
    """

    source: Skeleton
    target: Skeleton
    roles: dict[str, tuple[int, int]]

    def target_of(self, role: str) -> int:
        return self.roles[role][1]

    def source_of(self, role: str) -> int:
        return self.roles[role][0]

    @property
    def unmapped(self) -> list[str]:
        """Target joint names no role drives."""
        driven = {t for _, t in self.roles.values()}
        return [n for j, n in enumerate(self.target.joint_names) if j not in driven]


def missing_roles(skeleton: Skeleton) -> list[str]:
    """The required roles ``skeleton`` lacks (empty: it can be retargeted)."""
    return [r for r in REQUIRED_ROLES if r not in skeleton.roles]


def map_joints(source: Skeleton, target: Skeleton) -> JointMap:
    """Pair the roles of ``source`` and ``target``; an error names the required roles either one lacks."""
    for which, sk in (("source", source), ("target", target)):
        miss = missing_roles(sk)
        if miss:
            raise UsdInteractError(f"{which} skeleton {sk.name!r}: roles not found: {', '.join(miss)} "
                                   f"(give them with --roles FILE)")
    out: dict[str, tuple[int, int]] = {}
    used_s: set[int] = set()
    used_t: set[int] = set()
    for role in ROLES:
        if role in source.roles and role in target.roles:
            s, t = source.roles[role], target.roles[role]
            if s in used_s or t in used_t:
                continue
            out[role] = (s, t)
            used_s.add(s)
            used_t.add(t)
    # clavicles carry the shoulders' shrug: the joints right above both upper arms, where neither rig gives
    # them another role
    for side in "lr":
        s = int(source.parents[source.roles[f"{side}_shoulder"]])
        t = int(target.parents[target.roles[f"{side}_shoulder"]])
        if s >= 0 and t >= 0 and s not in used_s and t not in used_t:
            out[f"{side}_clavicle"] = (s, t)
            used_s.add(s)
            used_t.add(t)
    return JointMap(source, target, out)


__all__ = ["REQUIRED_ROLES", "JointMap", "map_joints", "missing_roles"]
