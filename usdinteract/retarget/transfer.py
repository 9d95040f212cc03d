"""Rotation transfer through the roles, root motion scaled by leg length, then feet and hands by IK.

For every mapped role the target joint's world rotation is the source
joint's times the rest alignment's constant offset, so each target bone
points where the source's bone points and twists as it twists, whatever the
two rigs' joint frames. Unmapped target joints keep their aligned rest
rotation relative to their parent. The hips follow the source's ground path
(where the composer placed each interaction) at the source's height times
the leg-length ratio; a root above the hips (a floor-level ``root`` joint)
follows the hips on the ground. Planted feet are then pinned to the
source's footprints by two-bone IK (:mod:`.reach`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..actions.skating import foot_joints
from ..motion.fk import forward_kinematics
from ..motion.quat import qmul, qrotate
from ..motion.skeleton import Skeleton
from .align import RestAlignment, align_rest
from .mapping import JointMap, map_joints
from .reach import plant_feet, qinv


@dataclass
class RetargetedMotion:
    """A target skeleton's local motion (metres, Y up): rotations (F, J, 4), translations (F, J, 3).

    ``skeleton`` is the target at the character's height (``scale`` times the
    asset); ``plants`` side -> the feet's plant weights (F,) the IK used.
    """

    skeleton: Skeleton
    rotations: np.ndarray
    translations: np.ndarray
    scale: float = 1.0
    plants: dict[str, np.ndarray] = field(default_factory=dict)

    def world(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (F, J, 4) and positions (F, J, 3)."""
        return forward_kinematics(self.skeleton, self.rotations, self.translations)


class Retargeter:
    """Plays ``source`` skeleton motion on ``target`` (both with roles; built once per pair, then per clip)."""

    def __init__(self, source: Skeleton, target: Skeleton) -> None:
        self.map: JointMap = map_joints(source, target)
        self.alignment: RestAlignment = align_rest(self.map)
        self.source, self.target = source, target
        self._source_feet = {"lr"[i]: js for i, js in enumerate(foot_joints(source))
                             if f"{'lr'[i]}_foot" in source.roles}
        t = target
        self._hips = t.roles["hips"]
        self._above_hips = []  # the hips' ancestors, root first
        j = int(t.parents[self._hips])
        while j >= 0:
            self._above_hips.insert(0, j)
            j = int(t.parents[j])
        self._driven = {tj: role for role, (_, tj) in self.map.roles.items()}

    @property
    def leg_scale(self) -> float:
        """Target leg length over source leg length (at the asset's own size)."""
        return self.alignment.leg_scale

    @property
    def body_scale(self) -> float:
        """Target standing height over source standing height (at the asset's own size)."""
        return self.alignment.body_scale

    def transfer(self, rotations: np.ndarray, translations: np.ndarray, fps: float, scale: float = 1.0,
                 plant: bool = True) -> RetargetedMotion:
        """The target's motion for source local ``rotations`` (F, Js, 4) / ``translations`` (F, Js, 3).

        ``scale`` sizes the target uniformly (height variation: longer legs,
        higher hips, bigger reach); ``plant`` pins planted feet by IK.
        """
        src = self.source
        sq, sp = forward_kinematics(src, rotations, translations)
        return self.transfer_world(sq, sp, fps, scale, plant)

    def transfer_world(self, sq: np.ndarray, sp: np.ndarray, fps: float, scale: float = 1.0,
                       plant: bool = True, source_size: float = 1.0) -> RetargetedMotion:
        """:meth:`transfer` from the source's world rotations (F, Js, 4) and positions (F, Js, 3);
        ``source_size``: the source skeleton was played scaled by it as a whole (a character composed with
        longer strides), so its hips and feet are that much higher already."""
        tgt = self.target if scale == 1.0 else self.target.scaled(scale)
        nf, nj = sq.shape[0], tgt.num_joints
        rest = self.alignment.rest_rotations
        rot = np.broadcast_to(rest, (nf, nj, 4)).copy()
        trans = np.broadcast_to(tgt.rest_translations, (nf, nj, 3)).copy()
        world = np.empty((nf, nj, 4))
        for j in range(nj):
            p = int(tgt.parents[j])
            role = self._driven.get(j)
            if role is not None:
                s, _ = self.map.roles[role]
                world[:, j] = qmul(sq[:, s], self.alignment.offsets[role])
                rot[:, j] = world[:, j] if p < 0 else qmul(qinv(world[:, p]), world[:, j])
            else:
                world[:, j] = rot[:, j] if p < 0 else qmul(world[:, p], rot[:, j])
        k = self.leg_scale * scale / source_size
        hips_at = sp[:, self.source.roles["hips"]] * np.array([1.0, k, 1.0])
        self._place_hips(tgt, rot, trans, world, hips_at)
        plants: dict[str, np.ndarray] = {}
        if plant:
            rot, plants = plant_feet(tgt, rot, trans, sp, self._source_feet, k)
        return RetargetedMotion(tgt, rot, trans, float(scale), plants)

    def _place_hips(self, tgt: Skeleton, rot: np.ndarray, trans: np.ndarray, world: np.ndarray,
                    hips_at: np.ndarray) -> None:
        """Translations putting the hips at ``hips_at`` (F, 3): a root above them slides along the ground."""
        h = self._hips
        if not self._above_hips:
            trans[:, h] = hips_at
            return
        root = self._above_hips[0]
        rest_y = tgt.rest_translations[root, 1]
        trans[:, root] = np.stack([hips_at[:, 0], np.full(len(hips_at), rest_y), hips_at[:, 2]], axis=-1)
        # world positions down the (unmapped) chain from the root to the hips' parent
        pos = trans[:, root].copy()
        for j in self._above_hips[1:]:
            pos = pos + qrotate(world[:, int(tgt.parents[j])], trans[:, j])
        parent = int(tgt.parents[h])
        trans[:, h] = qrotate(qinv(world[:, parent]), hips_at - pos)


__all__ = ["RetargetedMotion", "Retargeter"]
