"""Shared test helpers: data paths, stage copies, a small synthetic library, UsdSkel read-back, assertions.

Fixtures live in ``conftest.py``; this module holds plain functions the tests import by name. Everything
that reads a stage here goes through pxr (UsdSkel, UsdGeom) only, never the project's own readers, so the
tests that use it check what other USD tools would see.
"""

from __future__ import annotations

import os
import shutil
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel
from scipy.spatial.transform import Rotation

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
DATA = TESTS / "data"
BUILTIN_PATTERNS_FILE = ROOT / "examples" / "builtin" / "patterns.toml"
BANDAI_ANNOTATIONS = ROOT / "examples" / "bandai" / "annotations.toml"
BANDAI_PATTERNS_FILE = ROOT / "examples" / "bandai" / "patterns.toml"
BANDAI = Path(
    os.environ.get(
        "USDINTERACT_BANDAI",
        ROOT.parent / "shared" / "mocap" / "bandai-namco-research-motiondataset-1",
    )
)

TORSO_RADIUS = 0.11         # m (DESIGN: torso capsules); two torso axes closer than 2 radii penetrate
MAX_ROOT_SPEED = 8.0        # m/s between consecutive frames
INTERACTION_EVENT = "UsdInteractInteractionEvent"


def bandai_files() -> list[Path]:
    """The real mocap's BVH files, sorted; empty when the data set is absent."""
    return sorted(BANDAI.glob("*.bvh")) if BANDAI.is_dir() else []


def copy_stage(root: str | Path, dest: str | Path) -> Path:
    """Copy the folder of the stage ``root`` (all its layers) into folder ``dest``; the copy's root path.

    The copies are writable even when the source is a shared read-only fixture.
    """
    root, dest = Path(root), Path(dest)
    shutil.copytree(root.parent, dest, copy_function=shutil.copyfile, dirs_exist_ok=True)
    return dest / root.name


# --- a small synthetic library --------------------------------------------------------------
def synthetic_skeleton():
    """An 11-joint skeleton with random rest rotations (one with w < 0) and two end sites."""
    from usdinteract import Skeleton

    names = ["Hips", "Spine", "Head", "UpperArm_L", "Hand_L", "UpperArm_R", "Hand_R",
             "UpperLeg_L", "Foot_L", "UpperLeg_R", "Foot_R"]
    parents = [-1, 0, 1, 1, 3, 1, 5, 0, 7, 0, 9]
    offsets = [[0, 0.9, 0], [0, 0.3, 0], [0, 0.3, 0], [0.2, 0.2, 0], [0.5, 0, 0], [-0.2, 0.2, 0],
               [-0.5, 0, 0], [0.1, 0, 0], [0, -0.85, 0], [-0.1, 0, 0], [0, -0.85, 0]]
    rng = np.random.default_rng(1)
    rest = Rotation.from_rotvec(rng.normal(0, 0.2, (11, 3))).as_quat()
    rest[3] *= -1  # a w < 0 rest quaternion must keep its sign through USD
    return Skeleton(names, np.array(parents), np.array(offsets, float), rest_rotations=rest,
                    end_sites={2: np.array([0, 0.1, 0]), 4: np.array([0.1, 0, 0])}, name="synth")


def synthetic_clip(skel, name: str, nf: int, seed: int):
    """``nf`` frames of smooth random joint rotations, the root drifting 1 m in x and 2 m in z."""
    from usdinteract import MotionClip

    rng = np.random.default_rng(seed)
    t = np.arange(nf)[:, None, None]
    rv = rng.normal(0, 0.5, (1, skel.num_joints, 3)) * np.sin(t / 7.0 + rng.uniform(0, 6, (1, skel.num_joints, 1)))
    rots = Rotation.from_rotvec(rv.reshape(-1, 3)).as_quat().reshape(nf, -1, 4)
    trans = np.tile(skel.offsets, (nf, 1, 1))
    trans[:, 0] += np.stack([np.linspace(0, 1, nf), 0.05 * np.sin(np.arange(nf)), np.linspace(0, 2, nf)], -1)
    return MotionClip(name, skel, rots, trans, fps=30.0, source=f"/nowhere/{name}.bvh", meta={"scale": 0.01})


def synthetic_library():
    """Two clips ("take-1:a" 40 frames, "take 2" 25 frames; names USD must escape), poses stand and guard,
    four units (jab-1 with launch parameters, walk, back, and "stand", named like a pose)."""
    from usdinteract import ActionUnit, MotionLibrary, StandardPose
    from usdinteract.actions.unit import LaunchParams

    skel = synthetic_skeleton()
    clips = {"take-1:a": synthetic_clip(skel, "take-1:a", 40, 2), "take 2": synthetic_clip(skel, "take 2", 25, 3)}
    poses = {"stand": StandardPose("stand", np.arange(6, dtype=float) / 8, [("take-1:a", 0), ("take 2", 24)]),
             "guard": StandardPose("guard", np.ones(6), [("take-1:a", 39)])}
    units = [
        ActionUnit("jab-1", "jab", "take-1:a", 0, 20, key_frame=10, effector="Hand_L", start_pose="stand",
                   end_pose="guard", launch=LaunchParams("Hand_L", 10, 0.75, 0.125, 1.25, np.array([0.5, 1.25, 0.5]))),
        ActionUnit("walk", "walk", "take-1:a", 20, 39, start_pose="guard", end_pose="stand"),
        ActionUnit("back", "walk", "take 2", 0, 24, start_pose="stand", end_pose="stand"),
        ActionUnit("stand", "other", "take 2", 3, 9, start_pose="stand", end_pose="stand"),  # name = a pose's
    ]
    return MotionLibrary(clips, units, poses, fps=30.0, name="synthlib")


# --- UsdSkel read-back -------------------------------------------------------------------------
def _skeleton_and_root(prim: Usd.Prim) -> tuple[Usd.Prim, Usd.Prim]:
    """The Skeleton at or under ``prim`` and the SkelRoot above it."""
    skel = prim if prim.IsA(UsdSkel.Skeleton) else next(p for p in Usd.PrimRange(prim) if p.IsA(UsdSkel.Skeleton))
    root = skel
    while not root.IsA(UsdSkel.Root):
        root = root.GetParent()
        assert root.IsValid(), f"{skel.GetPath()} has no SkelRoot above it"
    return skel, root


def skel_world_positions(stage: Usd.Stage, prim: Usd.Prim, frames=None) -> np.ndarray:
    """(F, J, 3) joint world positions of the Skeleton at or under ``prim`` as pxr's UsdSkel evaluates them
    (skeleton plus prim transforms), at ``frames`` (default: the stage's start to end time code)."""
    skel, root = _skeleton_and_root(prim)
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(root), Usd.PrimDefaultPredicate)
    query = cache.GetSkelQuery(UsdSkel.Skeleton(skel))
    assert query and query.GetAnimQuery(), skel.GetPath()
    if frames is None:
        frames = range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)
    xf = UsdGeom.XformCache()
    out = []
    for f in frames:
        xf.SetTime(Usd.TimeCode(f))
        out.append(np.array(query.ComputeJointWorldTransforms(xf))[:, 3, :3])
    return np.array(out)


def skel_joint_roles(prim: Usd.Prim) -> tuple[list[str], dict[str, int]]:
    """Joint names and role -> joint index, as the project authors them on the Skeleton at or under ``prim``."""
    skel, _ = _skeleton_and_root(prim)
    names = list(skel.GetAttribute("usdinteract:jointNames").Get())
    roles = dict(zip(skel.GetAttribute("usdinteract:roleNames").Get(),
                     skel.GetAttribute("usdinteract:roleJoints").Get(), strict=True))
    return names, roles


def segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Closest distance between segments p0-p1 and q0-q1 (..., 3), vectorized (Ericson, RTCD 5.1.9)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = (d1 * d1).sum(-1), (d2 * d2).sum(-1), (d2 * r).sum(-1)
    c, b = (d1 * r).sum(-1), (d1 * d2).sum(-1)
    eps = 1e-12
    denom = a * e - b * b
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.maximum(denom, eps), 0.0, 1.0), 0.0)
    t = (b * s + f) / np.maximum(e, eps)
    s = np.where(t < 0.0, np.clip(-c / np.maximum(a, eps), 0.0, 1.0), np.where(t > 1.0, np.clip(
        (b - c) / np.maximum(a, eps), 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(p0 + d1 * s[..., None] - (q0 + d2 * t[..., None]), axis=-1)


# --- a composed scene stage, read back through UsdSkel ---------------------------------------------
@dataclass
class Character:
    name: str
    path: str               # prim path
    present: np.ndarray     # (F,) bool: visible
    hips: np.ndarray        # (F, 3) world
    neck: np.ndarray        # (F, 3) world
    step: np.ndarray        # (F, J) rotation angle (rad) of each joint's local rotation from frame f-1 to f (0 at f=0)
    step_world: np.ndarray  # (F, J) the same for each joint's world rotation
    moving: np.ndarray      # (F,) largest joint displacement (m) from frame f-1 to f
    boundaries: list[int]   # frames at which the character's unit changes


@dataclass
class StageMotion:
    root: Path
    fps: float
    frames: np.ndarray
    joints: list[str]
    parents: np.ndarray
    chars: dict[str, Character]
    events: list[tuple[str, tuple[str, str], float, float]]   # (prim name, character names, start, end)


def _rot3(m: np.ndarray) -> np.ndarray:
    """Rotation parts (..., 3, 3) of row-vector affine matrices, scale removed."""
    r = m[..., :3, :3]
    return r / np.linalg.norm(r, axis=-1, keepdims=True)


def rotation_angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle of a b^T for (..., 3, 3) pairs."""
    tr = np.einsum("...ij,...ij->...", a, b)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def torso_joints(library) -> tuple[str, str]:
    """The joints the patch search's torso capsule spans (hips to neck, as patches.tracks picks them)."""
    sk = next(iter(library.clips.values())).skeleton
    r = sk.roles
    return sk.joint_names[r["hips"]], sk.joint_names[r.get("neck", r.get("head", r["hips"]))]


def read_stage_motion(root: Path, hips_joint: str, neck_joint: str, part: tuple[int, int] = (0, 1)) -> StageMotion:
    """Every /Scene/Characters SkelRoot of a composed stage through UsdSkel.Cache joint transforms times the
    Skeleton's UsdGeom transform, presence from visibility; the events from the InteractionEvent prims.

    ``part`` (k, n) reads only the k-th of n consecutive slices of the characters (see
    :func:`merge_stage_motions`). Asserts that every character is a SkelRoot whose Skeleton has an
    animation bound."""
    stage = Usd.Stage.Open(str(root))
    assert stage, root
    frames = np.arange(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)
    times = [Usd.TimeCode(float(t)) for t in frames]
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    pred = Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)
    cache, xf = UsdSkel.Cache(), UsdGeom.XformCache()
    chars: dict[str, Character] = {}
    joint_names: list[str] = []
    parents = np.zeros(0, int)
    prims = stage.GetPrimAtPath("/Scene/Characters").GetChildren()
    k, n = part
    size = -(-len(prims) // n)
    for prim in prims[k * size:(k + 1) * size]:
        assert prim.IsA(UsdSkel.Root), prim.GetPath()
        cache.Populate(UsdSkel.Root(prim), pred)
        skel = next(p for p in Usd.PrimRange(prim, pred) if p.IsA(UsdSkel.Skeleton))
        q = cache.GetSkelQuery(UsdSkel.Skeleton(skel))
        assert q and q.GetAnimQuery(), prim.GetPath()
        joint_names = [str(j).rsplit("/", 1)[-1] for j in q.GetJointOrder()]
        parents = np.array(q.GetTopology().GetParentIndices())
        ih, ineck = joint_names.index(hips_joint), joint_names.index(neck_joint)
        img = UsdGeom.Imageable(prim)
        skel_space = np.array([np.asarray(q.ComputeJointSkelTransforms(tc)) for tc in times])   # (F, J, 4, 4)
        # An instanced Skeleton's query belongs to the prototype: the placement comes from the instance proxy.
        l2w = np.empty((len(times), 4, 4))
        for i, tc in enumerate(times):
            xf.SetTime(tc)
            l2w[i] = np.asarray(xf.GetLocalToWorldTransform(skel))
        world = skel_space @ l2w[:, None]
        present = np.array([img.ComputeVisibility(tc) != UsdGeom.Tokens.invisible for tc in times])
        pos = world[:, :, 3, :3] * mpu
        rot = _rot3(world)
        local = rot.copy()
        has_parent = parents >= 0
        # row vectors: world_j = local_j @ world_parent  ->  local_j = world_j @ world_parent^T
        local[:, has_parent] = rot[:, has_parent] @ np.swapaxes(rot[:, parents[has_parent]], -1, -2)
        step = np.zeros((len(frames), len(joint_names)))
        step[1:] = rotation_angles(local[1:], local[:-1])
        step_world = np.zeros((len(frames), len(joint_names)))
        step_world[1:] = rotation_angles(rot[1:], rot[:-1])
        moving = np.zeros(len(frames))
        moving[1:] = np.linalg.norm(pos[1:] - pos[:-1], axis=-1).max(axis=-1)
        anim = stage.GetPrimAtPath(UsdSkel.BindingAPI(prim).GetAnimationSourceRel().GetTargets()[0])
        starts = sorted({int(s) for s in anim.GetAttribute("usdinteract:segmentStarts").Get()})
        name = prim.GetName()
        chars[name] = Character(name, str(prim.GetPath()), present, pos[:, ih].copy(), pos[:, ineck].copy(),
                                step.astype(np.float32), step_world.astype(np.float32), moving,
                                [s for s in starts if s > frames[0]])
    by_path = {str(p.GetPath()): p.GetName() for p in prims}
    events = []
    for p in stage.Traverse():
        if p.GetTypeName() == INTERACTION_EVENT:
            who = tuple(by_path.get(str(t), str(t)) for t in p.GetRelationship("characters").GetTargets())
            events.append((p.GetName(), who, p.GetAttribute("startTime").Get(), p.GetAttribute("endTime").Get()))
    return StageMotion(root, stage.GetTimeCodesPerSecond(), frames, joint_names, parents, chars, events)


def merge_stage_motions(parts: list[StageMotion]) -> StageMotion:
    """The whole stage from its ``read_stage_motion`` parts (0..n-1, in order)."""
    first = parts[0]
    chars = {name: c for m in parts for name, c in m.chars.items()}
    joints = next((m.joints for m in parts if m.chars), first.joints)
    parents = next((m.parents for m in parts if m.chars), first.parents)
    return StageMotion(first.root, first.fps, first.frames, joints, parents, chars, first.events)


def min_torso_distance(m: StageMotion) -> tuple[float, tuple]:
    """Smallest hips-neck axis distance over all frames and pairs of present characters, and where
    (frame, character, character)."""
    cs = list(m.chars.values())
    hips = np.stack([c.hips for c in cs], axis=1)    # (F, N, 3)
    neck = np.stack([c.neck for c in cs], axis=1)
    live = np.stack([c.present for c in cs], axis=1)
    reach = 2 * TORSO_RADIUS + 2 * np.linalg.norm(neck - hips, axis=-1).max() + 0.01
    best, where = np.inf, None
    iu, ju = np.triu_indices(len(cs), 1)
    for f in range(hips.shape[0]):
        g = hips[f]
        near = (np.linalg.norm(g[iu] - g[ju], axis=-1) < reach) & live[f, iu] & live[f, ju]
        if not near.any():
            continue
        a, b = iu[near], ju[near]
        d = segment_distance(hips[f, a], neck[f, a], hips[f, b], neck[f, b])
        k = int(np.argmin(d))
        if d[k] < best:
            best, where = float(d[k]), (int(m.frames[f]), cs[a[k]].name, cs[b[k]].name)
    return best, where


def max_root_speed(m: StageMotion) -> tuple[float, tuple]:
    """Largest hips speed (m/s) between consecutive frames a character is present in, and where
    (character, frame)."""
    best, where = 0.0, None
    for c in m.chars.values():
        both = c.present[1:] & c.present[:-1]
        v = np.linalg.norm(np.diff(c.hips, axis=0), axis=-1) * m.fps
        v[~both] = 0.0
        k = int(np.argmax(v))
        if v[k] > best:
            best, where = float(v[k]), (c.name, int(m.frames[k + 1]))
    return best, where


# --- assertions ------------------------------------------------------------------------------------
def assert_no_torso_penetration(m: StageMotion, tolerance: float = 1e-4, explain=None) -> float:
    """No two present characters' torso axes come closer than two torso radii (less ``tolerance``);
    ``explain(where)`` adds to the failure message. Returns the smallest distance."""
    d, where = min_torso_distance(m)
    if d < 2 * TORSO_RADIUS - tolerance:
        extra = f"; {explain(where)}" if explain else ""
        raise AssertionError(f"torsos {d:.3f} m apart (< {2 * TORSO_RADIUS} m) at frame {where[0]} "
                             f"({where[1]}, {where[2]}){extra}")
    return d


def assert_root_speed(m: StageMotion, limit: float = MAX_ROOT_SPEED) -> float:
    """Every character's root moves at a human speed (at most ``limit`` m/s); returns the largest speed."""
    v, where = max_root_speed(m)
    assert v <= limit, (v, where)
    return v


def assert_every_character_animated(m: StageMotion) -> None:
    """Every character (each bound to a SkelAnimation, see ``read_stage_motion``) moves while present."""
    still = [c.name for c in m.chars.values() if not (c.moving[1:][c.present[1:] & c.present[:-1]] > 1e-4).any()]
    assert m.chars and not still, f"{len(still)} of {len(m.chars)} characters never move: {still[:10]}"


def assert_valid_stage(path: str | Path, warnings: bool = True) -> list:
    """``api.check`` finds no errors (nor any warning with ``warnings=False``; info lines only report
    measures, such as the share of hits that land); returns the issues."""
    from usdinteract import api

    issues = api.check(path)
    bad = [i for i in issues if i.is_error or (not warnings and i.severity != "info")]
    assert not bad, api.format_issues(issues)
    return issues


def assert_one_line_error(result, *needles: str, code: int = 1) -> str:
    """A failed CLI run (click ``Result`` or ``subprocess.CompletedProcess``): exit status ``code``, one line on
    stderr naming every needle, no traceback. Returns that line."""
    status = result.exit_code if hasattr(result, "exit_code") else result.returncode
    stdout, stderr = result.stdout or "", result.stderr or ""
    assert status == code, (status, stdout, stderr)
    assert "Traceback" not in stdout + stderr, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def child_pids(pid: int) -> list[int]:
    """Linux: the processes ``pid`` started (none once it, or one of its threads, is gone)."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(k) for k in (task / "children").read_text().split()]
        except FileNotFoundError:
            continue
    return out


def kill_pool_once_a_tile_is_written(folder: Path, killed: list, stop: threading.Event,
                                     until_killed: bool = False) -> None:
    """SIGKILL this process's pool workers (the forkserver's children) once a tile's first layer has appeared in
    ``folder`` (the write's temporary folder), recording their pids in ``killed``; ``until_killed``: sweep again
    until one was found (else one sweep, and the run may complete first)."""
    while not stop.is_set():
        if any(folder.rglob("SCENE_anim_t*.usdc")):
            for server in child_pids(os.getpid()):
                if "forkserver" in Path(f"/proc/{server}/cmdline").read_text(errors="replace"):
                    for pid in child_pids(server):
                        os.kill(pid, signal.SIGKILL)
                        killed.append(pid)
            if killed or not until_killed:
                return
        time.sleep(0.005)
