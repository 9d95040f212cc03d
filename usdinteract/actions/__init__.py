"""Actions: action units, standard poses and the action-level motion graph."""

from .library import MotionLibrary
from .unit import ActionUnit, LaunchParams, StandardPose, label_kind

__all__ = ["ActionUnit", "LaunchParams", "MotionLibrary", "StandardPose", "label_kind"]

# Stage entry points (import lazily-heavy modules here; none of them import the CLI).
from .annotations import Annotations, load_annotated_clips, read_annotations, write_annotations  # noqa: E402
from .blend import blend_clips, concatenate  # noqa: E402
from .build import build_library, library_from_builtin, library_from_bvh  # noqa: E402
from .launch import compute_launch_params, launch_params  # noqa: E402
from .poses import cluster_standard_poses, nearest_pose, pose_features  # noqa: E402
from .segment import annotations_from_proposals, propose_units  # noqa: E402

__all__ += [
    "Annotations", "annotations_from_proposals", "blend_clips", "build_library", "cluster_standard_poses",
    "compute_launch_params", "concatenate", "launch_params", "library_from_builtin", "library_from_bvh",
    "load_annotated_clips", "nearest_pose", "pose_features", "propose_units", "read_annotations",
    "write_annotations",
]
