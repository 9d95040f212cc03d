"""Blender round trips for the tests: find a Python with ``bpy``, import a stage there, compare with pxr's UsdSkel.

Blender bundles its own USD and pins numpy below 2, so it never runs inside the pytest process: ``blender_probe.py``
runs in a separate interpreter (``USDINTERACT_BLENDER_PYTHON``, else ``.venv-blender/bin/python`` as ``make test``
installs it, else this interpreter if it has ``bpy``) and reports what Blender imported as JSON. The reference is
pxr's UsdSkel (``helpers.skel_world_positions`` for the joints, ``UsdSkel.SkinningQuery`` for the mesh points),
converted to Blender's axes: Blender is Z up and its USD importer turns a Y-up stage by +90 degrees about X, so
a USD point (x, y, z) lands at (x, -z, y); metres stay metres (metersPerUnit 1); time code t is Blender frame t.
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from helpers import ROOT, TESTS, skel_world_positions
from pxr import Usd, UsdGeom, UsdSkel, Vt

PYTHON_ENV = "USDINTERACT_BLENDER_PYTHON"
BLENDER_VENV_PYTHON = ROOT / ".venv-blender" / "bin" / "python"
PROBE = TESTS / "blender_probe.py"


@functools.cache
def blender_python() -> tuple[str | None, str]:
    """(interpreter that imports bpy, or None; why not). Checked once per process."""
    tried = []
    env = os.environ.get(PYTHON_ENV)
    candidates = [env] if env else [str(BLENDER_VENV_PYTHON), sys.executable]
    for py in candidates:
        if not py or not Path(py).exists():
            tried.append(f"{py}: not found")
            continue
        r = subprocess.run([py, "-c", "import bpy"], capture_output=True, text=True, timeout=300)
        if r.returncode == 0:
            return py, ""
        last = (r.stderr.strip().splitlines() or ["no output"])[-1]
        tried.append(f"{py}: {last}")
    return None, ("bpy (Blender as a Python module, PyPI bpy==5.0.1 for Python 3.11) cannot be imported: "
                  + "; ".join(tried) + f" -- run `make test` (installs it into .venv-blender) or set {PYTHON_ENV}")


def usd_to_blender(p: np.ndarray) -> np.ndarray:
    """Y-up USD positions (..., 3) in Blender's Z-up world, as its USD importer places them."""
    p = np.asarray(p, dtype=np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def run_probe(stage: Path, frames: dict[str, list[int]], work: Path, vertex_step: int = 1,
              timeout: float = 600) -> dict:
    """Import ``stage`` into Blender in a subprocess; the probe's report (see ``blender_probe.py``)."""
    py, why = blender_python()
    if py is None:
        raise RuntimeError(why)
    work.mkdir(parents=True, exist_ok=True)
    req, out = work / "blender_request.json", work / "blender_report.json"
    req.write_text(json.dumps({"stage": str(stage), "frames": frames, "vertex_step": vertex_step}))
    r = subprocess.run([py, str(PROBE), str(req), str(out)], capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"Blender probe failed on {stage}:\n{r.stdout[-2000:]}\n{r.stderr[-4000:]}"
    return json.loads(out.read_text())


def skeletons(stage: Usd.Stage) -> list[Usd.Prim]:
    """Every Skeleton of the stage that the default traversal reaches (abstract prims, e.g. classes, excluded)."""
    return [p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)]


def animated_range(stage: Usd.Stage, skel: Usd.Prim) -> tuple[int, int]:
    """First and last time code at which ``skel``'s bound animation has joint samples (value clips included),
    within the stage's range."""
    skel_root = skel.GetParent()
    while not skel_root.IsA(UsdSkel.Root):
        skel_root = skel_root.GetParent()
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(skel_root), Usd.PrimDefaultPredicate)
    times = cache.GetSkelQuery(UsdSkel.Skeleton(skel)).GetAnimQuery().GetJointTransformTimeSamples()
    lo, hi = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    if times:
        lo, hi = max(lo, min(times)), min(hi, max(times))
    return int(np.ceil(lo)), int(np.floor(hi))


def default_frames(stage: Usd.Stage, skel: Usd.Prim, count: int = 3, grid: int = 1) -> list[int]:
    """``count`` frames spread over the skeleton's animated range, first to last, each moved down onto a
    multiple of ``grid`` inside the range (a coarse grid keeps the frames many skeletons share few)."""
    lo, hi = animated_range(stage, skel)
    first = -(-lo // grid) * grid
    return sorted({max(first, int(f) // grid * grid) for f in np.linspace(lo, hi, count)})


def skinned_points(stage: Usd.Stage, mesh: Usd.Prim, frames: list[int]) -> np.ndarray:
    """(F, V, 3) world points of a skinned mesh as pxr's UsdSkel skins them (skeleton space, then the Skeleton's
    world transform)."""
    root = mesh.GetParent()
    while not root.IsA(UsdSkel.Root):
        root = root.GetParent()
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(root), Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate))
    kq = cache.GetSkinningQuery(mesh)
    skel = UsdSkel.BindingAPI(mesh).GetInheritedSkeleton()
    sq = cache.GetSkelQuery(skel)
    rest = UsdGeom.Mesh(mesh).GetPointsAttr().Get()
    xf = UsdGeom.XformCache()
    out = []
    for f in frames:
        tc = Usd.TimeCode(float(f))
        pts = Vt.Vec3fArray(rest)
        assert kq.ComputeSkinnedPoints(sq.ComputeSkinningTransforms(tc), pts, tc), mesh.GetPath()
        xf.SetTime(tc)
        m = np.asarray(xf.GetLocalToWorldTransform(skel.GetPrim()))
        p = np.asarray(pts, dtype=np.float64)
        out.append(p @ m[:3, :3] + m[3, :3])
    return np.array(out)


@dataclass
class RoundTrip:
    """A stage imported into Blender next to pxr's evaluation of it, in Blender's axes (metres).

    Per Skeleton prim path: the frames compared, Blender's bone heads and pxr's joint positions (F, J, 3), and
    the armature's action name. Per skinned mesh path: its Skeleton's path, Blender's evaluated vertices and
    pxr's skinned points at those frames (every ``vertex_step``-th vertex), and its material's base colour.
    """

    report: dict
    frames: dict[str, list[int]] = field(default_factory=dict)
    blender_joints: dict[str, np.ndarray] = field(default_factory=dict)
    pxr_joints: dict[str, np.ndarray] = field(default_factory=dict)
    actions: dict[str, str | None] = field(default_factory=dict)
    mesh_skeleton: dict[str, str] = field(default_factory=dict)
    blender_points: dict[str, np.ndarray] = field(default_factory=dict)
    pxr_points: dict[str, np.ndarray] = field(default_factory=dict)
    colors: dict[str, list[float] | None] = field(default_factory=dict)

    def joint_error(self) -> float:
        """Largest distance (m) between a Blender bone head and pxr's joint, over every skeleton and frame."""
        return max(float(np.linalg.norm(self.blender_joints[k] - self.pxr_joints[k], axis=-1).max())
                   for k in self.pxr_joints)

    def point_error(self) -> float:
        """Largest distance (m) between a Blender deformed vertex and pxr's skinned point."""
        return max(float(np.linalg.norm(self.blender_points[k] - self.pxr_points[k], axis=-1).max())
                   for k in self.pxr_points)


def round_trip(stage_path: Path, work: Path, frames: dict[str, list[int]] | None = None,
               vertex_step: int = 1, grid: int = 1) -> RoundTrip:
    """Import ``stage_path`` into Blender and evaluate it with pxr at the same frames (default: first, middle and
    last animated frame of each Skeleton, on multiples of ``grid``)."""
    stage = Usd.Stage.Open(str(stage_path))
    assert stage, stage_path
    skels = skeletons(stage)
    if frames is None:
        frames = {str(s.GetPath()): default_frames(stage, s, grid=grid) for s in skels}
    report = run_probe(stage_path, frames, work, vertex_step)
    rt = RoundTrip(report, frames)
    arm_by_path = {a["path"]: (name, a) for name, a in report["armatures"].items()}
    for s in skels:
        key = str(s.GetPath())
        assert key in arm_by_path, f"no Blender armature for {key}; armatures: {sorted(arm_by_path)[:8]}"
        name, arm = arm_by_path[key]
        joints = [str(t).rsplit("/", 1)[-1] for t in UsdSkel.Skeleton(s).GetJointsAttr().Get()]
        order = [arm["bones"].index(j) for j in joints]
        fs = frames[key]
        rt.blender_joints[key] = np.array([arm["heads"][str(f)] for f in fs])[:, order]
        rt.pxr_joints[key] = usd_to_blender(skel_world_positions(stage, s, fs))
        rt.actions[key] = arm["action"]
    path_of_arm = {name: a["path"] for name, a in report["armatures"].items()}
    for m in report["meshes"].values():
        if m["armature"] is None:
            continue
        skel_path = path_of_arm[m["armature"]]
        prim = stage.GetPrimAtPath(m["path"])
        assert prim and prim.IsA(UsdGeom.Mesh), f"Blender mesh {m['path']} is no Mesh prim in the stage"
        fs = frames[skel_path]
        rt.mesh_skeleton[m["path"]] = skel_path
        rt.colors[m["path"]] = m["color"]
        rt.blender_points[m["path"]] = np.array([m["points"][str(f)] for f in fs])
        rt.pxr_points[m["path"]] = usd_to_blender(skinned_points(stage, prim, fs))[:, ::vertex_step]
    return rt


__all__ = ["PYTHON_ENV", "RoundTrip", "blender_python", "default_frames", "round_trip", "run_probe",
           "skinned_points", "usd_to_blender"]
