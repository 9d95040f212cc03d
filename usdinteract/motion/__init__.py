"""Motion: skeletons, clips, forward kinematics, importers, resampling."""

from .clip import MotionClip, heading_angles, wrap_angle, yaw_rotation
from .fk import end_site_positions, forward_kinematics
from .skeleton import Skeleton, infer_roles

__all__ = [
    "MotionClip", "Skeleton", "end_site_positions", "forward_kinematics",
    "heading_angles", "infer_roles", "wrap_angle", "yaw_rotation",
]
