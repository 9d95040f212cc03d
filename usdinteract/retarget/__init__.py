"""Retargeting: the library skeleton's motion played by another skeleton (a studio's character asset).

Pure numpy, no USD: :mod:`.mapping` pairs joints through their roles,
:mod:`.align` lines the target's rest pose up with the source's (joint frames
may differ: DCC rigs orient joints along their bones), :mod:`.transfer`
carries world rotations over and scales the root by leg length,
:mod:`.reach` keeps planted feet where the source had them (two-bone IK),
:mod:`.strikes` puts attacks on the retargeted opponent, :mod:`.playback`
retargets a whole scene's playback once per asset (value clips shared by its
characters), :mod:`.variation` picks each character's asset and height.
Reading assets and writing retargeted scenes is
:mod:`usdinteract.usd.character_assets` / :mod:`usdinteract.usd.retarget_io`.
"""

from .align import RestAlignment, align_rest
from .mapping import REQUIRED_ROLES, JointMap, map_joints
from .playback import RetargetedPlayback, baked_plan, retarget_playback
from .reach import plant_feet, reach_targets, swing_quaternions
from .scene import SourceCharacter, StrikeContact
from .transfer import RetargetedMotion, Retargeter
from .variation import character_heights, character_index, character_sizes, choose_assets

__all__ = ["REQUIRED_ROLES", "JointMap", "RestAlignment", "RetargetedMotion", "RetargetedPlayback", "Retargeter",
           "SourceCharacter", "StrikeContact", "align_rest", "baked_plan", "character_heights", "character_index",
           "character_sizes", "choose_assets", "map_joints", "plant_feet", "reach_targets", "retarget_playback",
           "swing_quaternions"]
