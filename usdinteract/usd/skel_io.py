"""UsdSkel authoring of Skeleton/MotionClip and reading any UsdSkel stage as source motion.

Matrices follow USD's row-vector convention: a joint's local matrix is
``[[R^T, 0], [t, 1]]`` for a column-vector rotation ``R`` and translation
``t``. Quaternion arrays cross the numpy boundary as (x, y, z, w) rows,
which is both scipy's order and what ``Vt.QuatfArray.FromNumpy`` expects.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom, UsdSkel, Vt
from scipy.spatial.transform import Rotation

from ..errors import SchemaError, UsdInteractError
from ..motion.clip import MotionClip
from ..motion.fk import forward_kinematics
from ..motion.roles import RoleMap, apply_role_map, read_role_map, roles_from_motion
from ..motion.skeleton import Skeleton
from . import names as N
from .stage import attr, authored, define_prim, rel, unique_names

VT = Sdf.ValueTypeNames

# Z-up (x, y, z) -> Y-up (x, z, -y): a -90 degree turn about +X.
_Z_TO_Y = Rotation.from_euler("x", -90, degrees=True)


# --- matrices ------------------------------------------------------------
def _to_matrices(rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """(..., 4) quats + (..., 3) translations -> (..., 4, 4) USD row-vector matrices."""
    rot = Rotation.from_quat(rotations.reshape(-1, 4)).as_matrix()
    m = np.zeros((rot.shape[0], 4, 4))
    m[:, :3, :3] = np.swapaxes(rot, 1, 2)
    m[:, 3, :3] = translations.reshape(-1, 3)
    m[:, 3, 3] = 1.0
    return m.reshape(rotations.shape[:-1] + (4, 4))


def _from_matrices(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(..., 4, 4) row-vector matrices -> (quats (..., 4), translations (..., 3), scales (..., 3))."""
    lin = np.swapaxes(m[..., :3, :3], -1, -2)  # column-vector linear part
    scale = np.linalg.norm(lin, axis=-2)
    rot = lin / np.where(scale > 0, scale, 1.0)[..., None, :]
    shape = m.shape[:-2]
    q = Rotation.from_matrix(rot.reshape(-1, 3, 3)).as_quat().reshape(shape + (4,))
    return q, m[..., 3, :3].copy(), scale


def rest_world_matrices(skeleton: Skeleton) -> np.ndarray:
    """(J, 4, 4) world matrices of the rest pose: UsdSkel bindTransforms."""
    wq, wp = forward_kinematics(skeleton, skeleton.rest_rotations[None], skeleton.rest_translations[None])
    return _to_matrices(wq[0], wp[0])


def joint_tokens(skeleton: Skeleton) -> list[str]:
    """UsdSkel joint paths with every element a valid identifier (BVH names may hold ':' or '-')."""
    names = unique_names(skeleton.joint_names)
    paths: list[str] = []
    for j, n in enumerate(names):
        p = skeleton.parents[j]
        paths.append(n if p < 0 else f"{paths[p]}/{n}")
    return paths


# --- authoring -----------------------------------------------------------
def author_skeleton(layer: Sdf.Layer, path: str, skeleton: Skeleton, anim_path: str | None = None) -> Sdf.PrimSpec:
    """A Skeleton prim spec with joints, rest and bind transforms, and the project's lossless extras.

    The original joint names, offsets, end sites and roles ride along as
    ``usdinteract:*`` custom attributes so a library reads back exactly.
    """
    spec = define_prim(layer, path, "Skeleton", apis=["SkelBindingAPI"] if anim_path else ())
    attr(spec, "joints", VT.TokenArray, Vt.TokenArray(joint_tokens(skeleton)), uniform=True)
    rest = _to_matrices(skeleton.rest_rotations, skeleton.rest_translations)
    attr(spec, "restTransforms", VT.Matrix4dArray, Vt.Matrix4dArray.FromNumpy(rest), uniform=True)
    attr(spec, "bindTransforms", VT.Matrix4dArray, Vt.Matrix4dArray.FromNumpy(rest_world_matrices(skeleton)),
         uniform=True)
    attr(spec, "purpose", VT.Token, "default", uniform=True)
    # Exact rest quaternions (sign included): a matrix round trip may flip q to -q.
    attr(spec, N.REST_ROTATIONS, VT.QuatdArray,
         Vt.QuatdArray.FromNumpy(np.asarray(skeleton.rest_rotations, float)), custom=True, uniform=True)
    attr(spec, N.SKELETON_NAME, VT.String, skeleton.name, custom=True, uniform=True)
    attr(spec, N.JOINT_NAMES, VT.StringArray, Vt.StringArray(list(skeleton.joint_names)), custom=True,
         uniform=True)
    attr(spec, N.OFFSETS, VT.Double3Array, Vt.Vec3dArray.FromNumpy(np.asarray(skeleton.offsets, float)),
         custom=True, uniform=True)
    ends = sorted(skeleton.end_sites)
    end_off = np.array([skeleton.end_sites[j] for j in ends], dtype=float).reshape(-1, 3)
    attr(spec, N.END_SITE_JOINTS, VT.IntArray, Vt.IntArray(ends), custom=True, uniform=True)
    attr(spec, N.END_SITE_OFFSETS, VT.Double3Array, Vt.Vec3dArray.FromNumpy(end_off), custom=True, uniform=True)
    roles = sorted(skeleton.roles.items())
    attr(spec, N.ROLE_NAMES, VT.StringArray, Vt.StringArray([r for r, _ in roles]), custom=True, uniform=True)
    attr(spec, N.ROLE_JOINTS, VT.IntArray, Vt.IntArray([int(j) for _, j in roles]), custom=True, uniform=True)
    if anim_path:
        rel(spec, "skel:animationSource", [anim_path])
    return spec


def author_animation(layer: Sdf.Layer, path: str, clip: MotionClip) -> Sdf.PrimSpec:
    """A SkelAnimation prim spec for ``clip``: translations, rotations, scales at frames 0..F-1.

    Call inside ``Sdf.ChangeBlock`` when authoring many clips.
    """
    spec = define_prim(layer, path, "SkelAnimation")
    attr(spec, "joints", VT.TokenArray, Vt.TokenArray(joint_tokens(clip.skeleton)), uniform=True)
    t_spec = attr(spec, "translations", VT.Float3Array)
    r_spec = attr(spec, "rotations", VT.QuatfArray)
    s_spec = attr(spec, "scales", VT.Half3Array)
    trans = np.ascontiguousarray(clip.translations, dtype=np.float32)
    rots = np.ascontiguousarray(clip.rotations, dtype=np.float32)
    ones = Vt.Vec3hArray.FromNumpy(np.ones((clip.skeleton.num_joints, 3), dtype=np.float16))
    # One sample per frame is inherent to USD time samples; each is a bulk numpy copy.
    for f in range(clip.num_frames):
        layer.SetTimeSample(t_spec.path, float(f), Vt.Vec3fArray.FromNumpy(trans[f]))
        layer.SetTimeSample(r_spec.path, float(f), Vt.QuatfArray.FromNumpy(rots[f]))
        layer.SetTimeSample(s_spec.path, float(f), ones)
    attr(spec, N.CLIP_NAME, VT.String, clip.name, custom=True, uniform=True)
    attr(spec, N.SOURCE, VT.String, clip.source, custom=True, uniform=True)
    attr(spec, N.FPS, VT.Double, float(clip.fps), custom=True, uniform=True)
    attr(spec, N.META, VT.String, json.dumps(clip.meta, sort_keys=True, default=_json_default),
         custom=True, uniform=True)
    return spec


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


def author_clip(layer: Sdf.Layer, root_path: str, clip: MotionClip) -> tuple[str, str, str]:
    """``root_path`` SkelRoot > Skeleton "Skel" (animationSource -> "Anim") > SkelAnimation "Anim".

    Returns (skel root, skeleton, animation) paths; the clip plays on its own in usdview.
    """
    root = str(root_path)
    skel_path, anim_path = f"{root}/Skel", f"{root}/Skel/Anim"
    define_prim(layer, root, "SkelRoot")
    author_skeleton(layer, skel_path, clip.skeleton, anim_path=anim_path)
    author_animation(layer, anim_path, clip)
    return root, skel_path, anim_path


# --- reading -------------------------------------------------------------
def skeleton_queries(stage: Usd.Stage, cache: UsdSkel.Cache, under: Sdf.Path | None = None
                     ) -> list[tuple[Usd.Prim, UsdSkel.SkeletonQuery]]:
    """(Skeleton prim as traversed, its query) for every Skeleton with a valid query below ``under`` (default:
    the whole stage), instance proxies included, after populating ``cache`` from the SkelRoots there.

    Under instancing the prim is the instance proxy (it carries the instance's
    placement) while the query belongs to the shared prototype.
    """
    pred = Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)
    root = stage.GetPrimAtPath(under) if under is not None else stage.GetPseudoRoot()
    out = []
    for prim in Usd.PrimRange(root, pred):
        if prim.IsA(UsdSkel.Root):
            cache.Populate(UsdSkel.Root(prim), pred)
    for prim in Usd.PrimRange(root, pred):
        if prim.IsA(UsdSkel.Skeleton):
            q = cache.GetSkelQuery(UsdSkel.Skeleton(prim))
            if q:
                out.append((prim, q))
    return out


def recorded_roles(skel_prim: Usd.Prim | None) -> dict[str, int]:
    """The role map a Skeleton prim records (``usdinteract:roleNames`` / ``roleJoints``): role -> joint index
    ({} when it records none)."""
    names = authored(skel_prim, N.ROLE_NAMES) if skel_prim else None
    joints = authored(skel_prim, N.ROLE_JOINTS) if skel_prim else None
    if names is None or joints is None:
        return {}
    return {str(r): int(j) for r, j in zip(names, joints, strict=True)}


def scene_skeletons(stage: Usd.Stage, cache: UsdSkel.Cache):
    """(SkelRoot, Skeleton prim, its query) of every scene character (under /Scene/Characters) with a valid
    Skeleton, in the stage's order."""
    root = stage.GetPrimAtPath(N.CHARACTERS)
    for prim in root.GetChildren() if root else []:
        if not prim.IsA(UsdSkel.Root):
            continue
        found = skeleton_queries(stage, cache, prim.GetPath())
        if found:
            yield (prim, *found[0])


def visible_frames(prim: Usd.Prim, frames) -> np.ndarray:
    """(F,) whether ``prim`` is visible (its computed visibility, the layout's entries and exits) at ``frames``."""
    img = UsdGeom.Imageable(prim)
    return np.array([img.ComputeVisibility(Usd.TimeCode(float(t))) != UsdGeom.Tokens.invisible for t in frames])


def joint_world_positions(query: UsdSkel.SkeletonQuery, skel_prim: Usd.Prim, times, xf: UsdGeom.XformCache
                          ) -> np.ndarray:
    """(F, J, 3) joint world positions at time codes ``times``, in stage units and axes.

    The joints' skeleton-space transforms composed with ``skel_prim``'s
    local-to-world transform: for an instanced skeleton the query belongs to
    the prototype, whose ComputeJointWorldTransforms would drop the
    instance's own placement, so ``skel_prim`` is the traversed (proxy) prim.
    ``xf`` is left at the last time.
    """
    pos = np.empty((len(times), len(query.GetJointOrder()), 3))
    for i, t in enumerate(times):
        tc = Usd.TimeCode(float(t))
        xf.SetTime(tc)
        m = np.asarray(query.ComputeJointSkelTransforms(tc)) @ np.asarray(xf.GetLocalToWorldTransform(skel_prim))
        pos[i] = m[:, 3, :3]
    return pos


def _skeleton_from_prim(
    skel_prim: Usd.Prim, topology_parents: np.ndarray, rest_q: np.ndarray, rest_t: np.ndarray, scale: float
) -> Skeleton:
    """Skeleton from a Skeleton prim, using the project's extras when present."""
    tokens = list(skel_prim.GetAttribute("joints").Get() or [])
    names = authored(skel_prim, N.JOINT_NAMES)
    names = list(names) if names is not None and len(names) == len(tokens) else [t.split("/")[-1] for t in tokens]
    offsets = authored(skel_prim, N.OFFSETS)
    offsets = np.array(offsets, dtype=float) * scale if offsets is not None and len(offsets) == len(tokens) else rest_t
    ends = authored(skel_prim, N.END_SITE_JOINTS)
    end_off = authored(skel_prim, N.END_SITE_OFFSETS)
    end_sites: dict[int, np.ndarray] = {}
    if ends is not None and end_off is not None:
        end_off = np.array(end_off, dtype=float).reshape(-1, 3) * scale
        end_sites = {int(j): end_off[i] for i, j in enumerate(ends)}
    roles = recorded_roles(skel_prim)
    return Skeleton(
        joint_names=names,
        parents=topology_parents,
        offsets=offsets,
        rest_rotations=rest_q,
        rest_translations=rest_t,
        end_sites=end_sites,
        roles=roles,
        name=str(authored(skel_prim, N.SKELETON_NAME, skel_prim.GetName())),
    )


def read_skel_clip(
    stage: Usd.Stage, skel_prim: Usd.Prim, cache: UsdSkel.Cache, where: str, name: str | None = None
) -> MotionClip | None:
    """One Skeleton prim with a bound animation as a MotionClip in metres, Y up, at the stage rate.

    Returns None when the skeleton has no animation. The skeleton prim's own
    (and its ancestors') transform is folded into the root joints.
    """
    skel = UsdSkel.Skeleton(skel_prim)
    query = cache.GetSkelQuery(skel)
    if not query:
        raise SchemaError("Skeleton is not valid (check its joints)", where=where,
                          prim=str(skel_prim.GetPath()))
    anim = query.GetAnimQuery()
    if not anim:
        return None
    topo = query.GetTopology()
    ok, why = topo.Validate()
    if not ok:
        raise SchemaError(f"bad joint topology: {why}", where=where, prim=str(skel_prim.GetPath()))
    parents = np.asarray(topo.GetParentIndices(), dtype=np.int64)
    nj = len(parents)
    if np.any(parents >= np.arange(nj)):
        raise SchemaError("joints must be listed parents first", where=where, prim=str(skel_prim.GetPath()))

    samples = list(anim.GetJointTransformTimeSamples())
    if len(samples) < 2:
        times = [Usd.TimeCode(samples[0]) if samples else Usd.TimeCode.Default()]
        step = 1.0
    else:
        # A uniform grid at the animation's own spacing (it may be sub-frame).
        step = float(np.median(np.diff(samples)))
        times = [Usd.TimeCode(float(t)) for t in np.arange(samples[0], samples[-1] + 0.5 * step, step)]
    src_fps = stage.GetTimeCodesPerSecond() / step

    local = np.array([np.array(query.ComputeJointLocalTransforms(t)) for t in times])
    if local.shape[1:] != (nj, 4, 4):
        raise SchemaError("animation does not cover the skeleton's joints", where=where, prim=str(skel_prim.GetPath()))
    l2w = np.array([np.array(skel.ComputeLocalToWorldTransform(t)) for t in times])
    # Without restTransforms the first frame stands in as the rest pose.
    rest = np.array(query.ComputeJointLocalTransforms(Usd.TimeCode.Default(), True)) if query.HasRestPose() \
        else local[0]

    mpu = UsdGeom.GetStageMetersPerUnit(stage)  # USD's fallback is centimetres
    z_up = UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z

    q, t, _ = _from_matrices(local)
    rq, rt, _ = _from_matrices(rest[None])
    rq, rt = rq[0], rt[0]
    wq, wt, ws = _from_matrices(l2w)  # (F, 4), (F, 3), (F, 3)
    s = ws.mean(axis=-1)  # uniform scale of the skeleton prim's space
    roots = np.nonzero(parents < 0)[0]
    # Fold the prim transform (scale s, rotation, translation) into root joints.
    t = t * s[:, None, None]
    w_rot = Rotation.from_quat(wq)
    for r in roots:
        t[:, r] = w_rot.apply(t[:, r]) + wt
        q[:, r] = (w_rot * Rotation.from_quat(q[:, r])).as_quat()
    rest_l2w = np.array(skel.ComputeLocalToWorldTransform(Usd.TimeCode.Default()))
    rwq, rwt, rws = _from_matrices(rest_l2w[None])
    rt = rt * rws[0].mean()
    for r in roots:
        rt[r] = Rotation.from_quat(rwq[0]).apply(rt[r]) + rwt[0]
        rq[r] = (Rotation.from_quat(rwq[0]) * Rotation.from_quat(rq[r])).as_quat()
    t *= mpu
    rt = rt * mpu
    if z_up:
        for r in roots:
            t[:, r] = _Z_TO_Y.apply(t[:, r])
            q[:, r] = (_Z_TO_Y * Rotation.from_quat(q[:, r])).as_quat()
            rt[r] = _Z_TO_Y.apply(rt[r])
            rq[r] = (_Z_TO_Y * Rotation.from_quat(rq[r])).as_quat()
    # Lossless extras are in the file's units; offsets/end sites scale with mpu * prim scale.
    skeleton = _skeleton_from_prim(skel_prim, parents, rq, rt, mpu * float(rws[0].mean()))
    prim = anim.GetPrim()
    stored = authored(prim, N.CLIP_NAME)
    if name:
        clip_name = name
    elif stored:
        clip_name = str(stored)
    else:
        clip_name = skel_prim.GetParent().GetName() if skel_prim.GetName() == "Skel" else skel_prim.GetName()
    meta_s = authored(prim, N.META)
    meta = json.loads(meta_s) if meta_s else {}
    return MotionClip(
        name=clip_name,
        skeleton=skeleton,
        rotations=q,
        translations=t,
        fps=src_fps,
        source=str(authored(prim, N.SOURCE, "") or where),
        meta=meta,
    )


def read_usdskel(
    path: str | Path, fps: float = 30.0, roles: RoleMap | str | Path | None = None
) -> dict[str, MotionClip]:
    """Every Skeleton with an animation in a UsdSkel stage, as clips in metres, Y up, at ``fps``.

    Stages in other units (metersPerUnit) or Z up are converted; animations
    at another rate are resampled. Skeletons without animation are skipped;
    a stage with no Skeleton, or none animated, is an error naming the prim.
    ``roles``: a role map (file or RoleMap) overriding the inferred joint roles.
    """
    from ..motion.resample import resample

    role_map = roles if isinstance(roles, RoleMap) or roles is None else read_role_map(roles)

    where = str(path)
    if not Path(path).is_file():
        raise UsdInteractError("no such file", where=where)
    stage = Usd.Stage.Open(where, Usd.Stage.LoadAll)
    if stage is None:
        raise UsdInteractError("not a USD stage", where=where)
    cache = UsdSkel.Cache()
    skels = [p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)]
    if not skels:
        dp = stage.GetDefaultPrim()
        raise SchemaError("no Skeleton prim in the stage", where=where, prim=str(dp.GetPath()) if dp else "/")
    # SkelRoots populate the cache; skeletons outside any SkelRoot are still read directly.
    for root in stage.Traverse():
        if root.IsA(UsdSkel.Root):
            cache.Populate(UsdSkel.Root(root), Usd.TraverseInstanceProxies())
    clips: dict[str, MotionClip] = {}
    missing: list[str] = []
    for sp in skels:
        clip = read_skel_clip(stage, sp, cache, where)
        if clip is None:
            missing.append(str(sp.GetPath()))
            continue
        if authored(sp, N.ROLE_NAMES) is None:
            # roles the names leave open take left and right from the animation's poses
            clip.skeleton.roles = roles_from_motion(clip.skeleton, clip.rotations, clip.translations)
        sk = clip.skeleton
        sk.roles = apply_role_map(sk.roles, sk.joint_names, sk.parents, role_map, f"{where} <{sp.GetPath()}>")
        name = clip.name
        if name in clips:
            name = str(sp.GetPath()).strip("/").replace("/", "_")
            clip.name = name
        if abs(clip.fps - fps) > 1e-9:
            clip = resample(clip, fps)
            clip.name = name
        clips[name] = clip
    if not clips:
        raise SchemaError("Skeleton has no animation (skel:animationSource)", where=where, prim=missing[0])
    return clips


def read_own_clip(skel_prim: Usd.Prim, anim_prim: Usd.Prim, where: str) -> MotionClip:
    """A clip written by :func:`author_clip`, read raw (no matrix round trip): exact float32 samples.

    The library layers are metres, Y up by construction, so no conversion applies.
    """
    path = str(anim_prim.GetPath())
    tok_s = list(skel_prim.GetAttribute("joints").Get() or [])
    tok_a = list(anim_prim.GetAttribute("joints").Get() or [])
    if tok_s != tok_a:
        raise SchemaError("SkelAnimation joints differ from its Skeleton's", where=where, prim=path)
    topo = UsdSkel.Topology(Vt.TokenArray(tok_s))
    parents = np.asarray(topo.GetParentIndices(), dtype=np.int64)
    t_attr, r_attr = anim_prim.GetAttribute("translations"), anim_prim.GetAttribute("rotations")
    times = t_attr.GetTimeSamples()
    if not times or list(times) != list(r_attr.GetTimeSamples()):
        raise SchemaError("translations and rotations need the same time samples", where=where, prim=path)
    trans = np.array([np.array(t_attr.Get(t)) for t in times], dtype=np.float64)
    rots = np.array([np.array(r_attr.Get(t)) for t in times], dtype=np.float64)
    nj = len(tok_s)
    if trans.shape[1:] != (nj, 3) or rots.shape[1:] != (nj, 4):
        raise SchemaError("animation arrays do not match the joint count", where=where, prim=path)
    rest_m = np.array(skel_prim.GetAttribute("restTransforms").Get())
    rq, rt, _ = _from_matrices(rest_m)
    exact = authored(skel_prim, N.REST_ROTATIONS)
    if exact is not None and len(exact) == nj:
        rq = np.array(exact, dtype=np.float64)
    skeleton = _skeleton_from_prim(skel_prim, parents, rq, rt, 1.0)
    meta_s = authored(anim_prim, N.META)
    fps = authored(anim_prim, N.FPS)
    return MotionClip(
        name=str(authored(anim_prim, N.CLIP_NAME, "") or skel_prim.GetParent().GetName()),
        skeleton=skeleton,
        rotations=rots,
        translations=trans,
        fps=float(fps) if fps else anim_prim.GetStage().GetTimeCodesPerSecond(),
        source=str(authored(anim_prim, N.SOURCE, "")),
        meta=json.loads(meta_s) if meta_s else {},
    )
