"""Assemble a MotionLibrary: validate units, cluster standard poses, compute launch parameters.

Three entry points share :func:`build_library`: annotated or auto-segmented
BVH files (:func:`library_from_bvh`) and the keyframed built-in repertoire
(:func:`library_from_builtin`).
"""

from __future__ import annotations

import inspect
from collections.abc import Iterable
from pathlib import Path

from tqdm import tqdm

from ..errors import UsdInteractError
from ..motion.clip import MotionClip
from .annotations import identifier, load_annotated_clips, read_annotations
from .complete import complete_library
from .launch import compute_launch_params
from .library import MotionLibrary
from .poses import DEFAULT_POSE_THRESHOLD, cluster_standard_poses
from .segment import classify_segment, propose_units
from .unit import ActionUnit, StandardPose


def validate_units(clips: dict[str, MotionClip], units: list[ActionUnit], fps: float) -> None:
    """Raise UsdInteractError naming the unit (and its clip's file) on any inconsistency."""
    names: set[str] = set()
    for u in units:
        if u.name in names:
            raise UsdInteractError(f"duplicate action unit name {u.name!r}")
        names.add(u.name)
        clip = clips.get(u.clip)
        if clip is None:
            raise UsdInteractError(f"unit {u.name!r}: no clip {u.clip!r} in the library")
        where = clip.source or None
        if abs(clip.fps - fps) > 1e-6:
            raise UsdInteractError(f"unit {u.name!r}: clip {u.clip!r} is {clip.fps} fps, library is {fps}", where)
        if not 0 <= u.start < u.end < clip.num_frames:
            raise UsdInteractError(
                f"unit {u.name!r}: frames [{u.start}, {u.end}] not inside clip {u.clip!r} (0..{clip.num_frames - 1})",
                where,
            )
        if u.key_frame is not None and not u.start <= u.key_frame <= u.end:
            raise UsdInteractError(f"unit {u.name!r}: key frame {u.key_frame} outside [{u.start}, {u.end}]", where)
        if u.effector is not None:
            try:
                clip.skeleton.index(u.effector)
            except KeyError:
                raise UsdInteractError(f"unit {u.name!r}: unknown effector {u.effector!r}", where) from None


def share_rest_poses(clips: dict[str, MotionClip]) -> None:
    """Give every clip of one skeleton the same rest pose: the first clip's, by name.

    Importers choose a rest pose per take; one skeleton must have one rest
    (and bind) pose, or the same motion would read differently from take to
    take (facing, for one, is measured against it).
    """
    refs: list = []
    for name in sorted(clips):
        skel = clips[name].skeleton
        ref = next((r for r in refs if r.same_topology(skel)), None)
        if ref is None:
            refs.append(skel)
            continue
        if ref is skel:
            continue
        skel.rest_rotations = ref.rest_rotations.copy()
        skel.rest_translations = ref.rest_translations.copy()
        skel.__dict__.pop("_head_forward", None)
        clips[name].__dict__.pop("world", None)


def skeleton_groups(clips: dict[str, MotionClip], units: list[ActionUnit] | None = None) -> list[list[str]]:
    """Clip names grouped by skeleton (``Skeleton.same_body``: joints, hierarchy, bone lengths).

    Groups come in the order their first clip appears among ``units`` (then
    by clip name), clips within a group likewise.
    """
    order = list(dict.fromkeys([u.clip for u in units or [] if u.clip in clips] + sorted(clips)))
    groups: list[list[str]] = []
    for name in order:
        skel = clips[name].skeleton
        group = next((g for g in groups if clips[g[0]].skeleton.same_body(skel)), None)
        if group is None:
            groups.append([name])
        else:
            group.append(name)
    return groups


def cluster_poses_per_skeleton(
    clips: dict[str, MotionClip], units: list[ActionUnit], *, threshold: float, velocity_weight: float = 0.0
) -> dict[str, StandardPose]:
    """Standard poses clustered separately for each skeleton, numbered on across skeletons.

    A pose is one skeleton's: poses of different skeletons (other rigs,
    actors of other heights) are not comparable joint by joint, and a unit
    may follow another only on the same skeleton, so each skeleton gets its
    own part of the action graph. With one skeleton this is
    ``cluster_standard_poses`` itself.
    """
    groups = skeleton_groups(clips, units)
    if len(groups) <= 1:
        return cluster_standard_poses(clips, units, threshold=threshold, velocity_weight=velocity_weight)
    poses: dict[str, StandardPose] = {}
    for group in groups:
        members = set(group)
        g_units = [u for u in units if u.clip in members]
        g_poses = cluster_standard_poses({c: clips[c] for c in group}, g_units, threshold=threshold,
                                         velocity_weight=velocity_weight)
        rename = {name: f"pose_{len(poses) + k}" for k, name in enumerate(g_poses)}
        for old, pose in g_poses.items():
            pose.name = rename[old]
            poses[pose.name] = pose
        for u in g_units:
            u.start_pose, u.end_pose = rename[u.start_pose], rename[u.end_pose]
    return poses


def build_library(
    clips: dict[str, MotionClip],
    units: list[ActionUnit],
    *,
    fps: float = 30.0,
    pose_threshold: float = DEFAULT_POSE_THRESHOLD,
    velocity_weight: float = 0.0,
    name: str = "Library",
    complete: bool = True,
) -> MotionLibrary:
    """Validate, cluster boundary poses into standard poses and fill launch parameters.

    Attacks without an effector get the one the segmenter's limb analysis
    finds. Units are updated in place and returned inside the library. With
    ``complete`` the graph's holes get synthesised units (actions.complete).
    """
    validate_units(clips, units, fps)
    share_rest_poses(clips)
    for u in units:
        if u.effector is None and u.kind == "attack":
            _, eff, _ = classify_segment(clips[u.clip], u.start, u.end)
            u.effector = eff
    poses = cluster_poses_per_skeleton(clips, units, threshold=pose_threshold, velocity_weight=velocity_weight)
    compute_launch_params(clips, units)
    library = MotionLibrary(clips=clips, units=units, poses=poses, fps=fps, name=name)
    if complete:
        complete_library(library)
    return library


def library_from_bvh(
    paths: Iterable[str | Path] = (),
    annotations: str | Path | None = None,
    auto: bool = False,
    fps: float = 30.0,
    units: str | float = "auto",
    *,
    pose_threshold: float | None = None,
    name: str = "Library",
    progress: bool = False,
    roles: str | Path | None = None,
    complete: bool = True,
) -> MotionLibrary:
    """A library from BVH files.

    With ``annotations`` the clips and units come from the annotation file;
    ``paths``, when given, select which annotated clips to use, and a path
    that is not annotated is auto-segmented if ``auto`` else rejected.
    Without annotations every path is auto-segmented. ``pose_threshold``
    defaults to the annotation file's, else DEFAULT_POSE_THRESHOLD. ``roles``
    is a role map file overriding the inferred joint roles of every clip;
    ``complete`` synthesises units where the graph has holes (actions.complete).
    BVH files are read leniently: a ``Frames:`` count off the way exporters
    write it reads the frames present, with a BvhWarning.
    """
    from ..motion.bvh import read_bvh
    from ..motion.roles import read_role_map

    role_map = read_role_map(roles) if roles is not None else None
    paths = [Path(p) for p in paths]
    clips: dict[str, MotionClip] = {}
    all_units: list[ActionUnit] = []
    to_segment: list[Path] = []
    thr = pose_threshold
    if annotations is not None:
        ann = read_annotations(annotations, bvh_files=paths or None)
        if thr is None:
            thr = ann.pose_threshold
        if paths:
            wanted = {p.resolve() for p in paths}
            ann.clips = [c for c in ann.clips if c.file in wanted]
            annotated = {c.file for c in ann.clips}
            for p in paths:
                if p.resolve() not in annotated:
                    if not auto:
                        raise UsdInteractError(
                            f"{p} is not in the annotation file (pass auto=True / --auto to segment it)",
                            where=annotations,
                        )
                    to_segment.append(p)
        if ann.clips:
            clips, all_units = load_annotated_clips(annotations, fps, annotations=ann, progress=progress,
                                                    roles=role_map)
    else:
        to_segment = paths
    for p in tqdm(to_segment, desc="segmenting BVH", unit="clip", disable=not progress or len(to_segment) < 4):
        cname = identifier(p.stem)
        if cname in clips:
            raise UsdInteractError(f"clip name {cname!r} used twice", where=p)
        clip = read_bvh(p, fps=fps, units=units, name=cname, roles=role_map, lenient=True)
        clips[cname] = clip
        all_units.extend(propose_units(clip))
    if not clips:
        raise UsdInteractError("no clips: give BVH paths or an annotation file")
    return build_library(clips, all_units, fps=fps, pose_threshold=thr or DEFAULT_POSE_THRESHOLD, name=name,
                         complete=complete)


def library_from_builtin(fps: float = 30.0, *, pose_threshold: float = DEFAULT_POSE_THRESHOLD,
                         complete: bool = True) -> MotionLibrary:
    """The keyframed built-in repertoire as a clustered library."""
    from .builtin import builtin_library

    kwargs = {"fps": fps} if "fps" in inspect.signature(builtin_library).parameters else {}
    lib = builtin_library(**kwargs)
    clips, units = (lib.clips, lib.units) if isinstance(lib, MotionLibrary) else lib
    return build_library(clips, list(units), fps=fps, pose_threshold=pose_threshold, name="Builtin",
                         complete=complete)
