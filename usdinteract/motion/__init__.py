"""Motion: skeletons, clips, forward kinematics, importers, resampling."""

from ..ground import wrap_angle
from .bvh import parse_bvh_text, read_bvh
from .clip import MotionClip, heading_angles, yaw_rotation
from .fk import end_site_positions, forward_kinematics
from .resample import resample
from .rest import choose_rest_pose
from .skeleton import Skeleton, infer_roles
from .units import UNIT_SCALES, detect_scale

__all__ = [
    "UNIT_SCALES", "MotionClip", "Skeleton", "choose_rest_pose", "detect_scale", "end_site_positions",
    "forward_kinematics", "heading_angles", "infer_roles", "parse_bvh_text", "read_bvh", "resample",
    "wrap_angle", "yaw_rotation",
]
