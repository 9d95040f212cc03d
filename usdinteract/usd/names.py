"""The usdinteract schema's prim paths and property names: the one place they are spelled.

Writers, readers, the validator and the preview import these (``from . import
names as N``), so a renamed attribute or moved scope changes in one line. The
values are the names authored in the files; ``schemas/schema.usda`` declares
the typed prims' properties, the ``usdinteract:``-namespaced ones are custom.
"""

from __future__ import annotations

# Namespace of the custom (non-schema) properties.
NS = "usdinteract:"

# --- library stage paths -------------------------------------------------------
LIBRARY = "/Library"
ACTIONS = f"{LIBRARY}/Actions"
MOTION = f"{LIBRARY}/Motion"
PATCHES = f"{LIBRARY}/Patches"
CONNECTIVITY = f"{LIBRARY}/Connectivity"
LIBRARY_PRIM = "Library"  # the library layers' defaultPrim

# --- scene stage paths ---------------------------------------------------------
SCENE = "/Scene"
CHARACTERS = "/Scene/Characters"
ANIMATIONS = "/Scene/Animations"
EVENTS = "/Scene/Events"
LIBRARY_REF = "/Scene/Library"
UNITS = "/Units"
ASSET_PREFIX = "CharacterAsset_"

# --- child prim names ------------------------------------------------------------
SKEL = "Skel"  # Skeleton under a clip's (or actor's) SkelRoot
ANIM = "Anim"  # SkelAnimation under that Skeleton
CHARACTER = "Character"  # a PatchActor's SkelRoot
UNITS_SCOPE = "Units"  # an exported patch actor's ActionUnit copies
POSES_SCOPE = "Poses"  # an exported patch's StandardPose copies
ACTOR_CHARACTERS = (1, 2)  # every InteractionPatch has one PatchActor per character


def actor_name(char: int) -> str:
    """Name of the PatchActor child of an InteractionPatch for character 1 or 2."""
    return f"Actor{char}"


# --- shared by several prim types ---------------------------------------------------
NAME = NS + "name"  # the object's own name when the prim name had to be made valid
START_POSE = "startPose"  # ActionUnit, PatchActor
END_POSE = "endPose"
START_POSE_NAME = NS + "startPoseName"  # a pose name with no StandardPose prim to target
END_POSE_NAME = NS + "endPoseName"
FPS = NS + "fps"  # InteractionPatch, SkelAnimation

# --- UsdInteractActionGraph -------------------------------------------------------
FRAMES_PER_SECOND = "framesPerSecond"
STANDARD_POSES = "standardPoses"
ACTION_UNITS = "actionUnits"
LIBRARY_NAME = NS + "libraryName"

# --- UsdInteractStandardPose ------------------------------------------------------
FEATURE = "feature"
MEMBERS = "members"

# --- UsdInteractActionUnit --------------------------------------------------------
LABEL = "label"
KIND = "kind"
CLIP = "clip"
START_FRAME = "startFrame"
END_FRAME = "endFrame"
KEY_FRAME = "keyFrame"
EFFECTOR = "effector"
REACH = "reach"
DIRECTION = "direction"
HEIGHT = "height"
EFFECTOR_OFFSET = "effectorOffset"
ANIMATION = "animation"
LAUNCH_EFFECTOR = NS + "launchEffector"  # only where the launch differs from the unit's own field
LAUNCH_KEY_FRAME = NS + "launchKeyFrame"
SOURCE_UNIT = NS + "sourceUnit"  # an exported patch's unit copy: where it came from
SOURCE_CLIP = NS + "sourceClip"
SOURCE_START_FRAME = NS + "sourceStartFrame"
SYNTHESIZED = NS + "synthesized"  # bool: a unit graph completion made (actions.complete), safe to delete
SYNTHESIZED_FROM = NS + "synthesizedFrom"  # rel: the source units a synthesised unit was made from
ATTACK = "attack"  # the kind token of a striking unit

# --- UsdInteractInteractionPatch ----------------------------------------------------
PATTERN = "pattern"
R = "r"
THETA1 = "theta1"
THETA2 = "theta2"
DELAY = "delay"
START_CONFIG = "startConfig"
END_CONFIG = "endConfig"
DURATION = "duration"
SCORE = "score"
SCORE_TERMS = "scoreTerms"
SCORE_VALUES = "scoreValues"
PATTERN_NAME = NS + "patternName"
LAYOUT_OFFSET = NS + "layoutOffset"  # grid translate of the patch's characters in the library stage

# --- UsdInteractPatchActor --------------------------------------------------------
CHARACTER_ID = "characterId"
ACTOR_UNITS = "units"  # rel: each played unit once, in first-use order
UNIT_START_TIMES = "unitStartTimes"
UNIT_ORDER = NS + "unitOrder"  # index into the units rel per played unit

# --- UsdInteractConnectivityTable -------------------------------------------------
TABLE_PATCHES = "patches"
ENTRY_KIND = "kind"
ENTRY_SOURCE = "source"
ENTRY_TARGET = "target"
ENTRY_CASE = "case"
CHARACTER_MAP = "characterMap"
CHARACTER_MAP_34 = "characterMap34"  # B's characters 3 and 4 (authored only when a patch has more than two)
TIME_OFFSET = "timeOffset"
PLACEMENT = "placement"
R_TOLERANCE = "rTolerance"
ANGLE_TOLERANCE = "angleTolerance"

# --- UsdInteractInteractionEvent --------------------------------------------------
EVENT_PATCH = "patch"
EVENT_CHARACTERS = "characters"
START_TIME = "startTime"
END_TIME = "endTime"
PATCH_NAME = NS + "patchName"
JOIN = NS + "join"

# --- scene characters and their SkelAnimations --------------------------------------
CHARACTER_NAME = NS + "characterName"
SEGMENT_UNITS = NS + "segmentUnits"
SEGMENT_STARTS = NS + "segmentStarts"
SEGMENT_ENDS = NS + "segmentEnds"
SEGMENT_PATCHES = NS + "segmentPatches"
SCENE_SEED = NS + "seed"
SCENE_ARENA = NS + "arena"
SOURCE_NAMES = NS + "sourceNames"
SOURCE_OFFSETS = NS + "sourceOffsets"
SOURCE_LENGTHS = NS + "sourceLengths"
# presence of a scene character, on its prim in the events layer (frames)
ENTRY_TIME = NS + "entryTime"
EXIT_TIME = NS + "exitTime"
ELIMINATED_TIME = NS + "eliminatedTime"

# --- project extras on UsdSkel prims ----------------------------------------------
JOINT_NAMES = NS + "jointNames"  # Skeleton
OFFSETS = NS + "offsets"
END_SITE_JOINTS = NS + "endSiteJoints"
END_SITE_OFFSETS = NS + "endSiteOffsets"
ROLE_NAMES = NS + "roleNames"
ROLE_JOINTS = NS + "roleJoints"
SKELETON_NAME = NS + "skeletonName"
REST_ROTATIONS = NS + "restRotations"
CLIP_NAME = NS + "clipName"  # SkelAnimation
META = NS + "meta"
SOURCE = NS + "source"
