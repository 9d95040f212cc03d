"""Run by a Python that has Blender's ``bpy`` (never by pytest itself): import a USD stage, report what Blender made.

``python blender_probe.py REQUEST.json OUT.json``. The request holds ``stage`` (a .usda/.usdc/.usdz path) and
``frames``: Skeleton prim path -> the frames to sample that armature (and the meshes its modifiers deform) at;
``"*"`` applies to every armature. The report (JSON) holds the import time, the process's peak memory, the scene's
frame range and rate, and per armature its object and action names, its bones, and the world position of every
bone head at each requested frame; per mesh its armature, material colour, whether it has custom (authored)
normals, and the world position of every ``vertex_step``-th evaluated (deformed) vertex at those frames; with
``play`` (frames), the seconds stepping through them (every armature and mesh evaluated). Blender
object names are mapped back to prim paths through their parents, with Blender's ``.001`` suffixes removed.

Kept free of the project and of pxr: Blender bundles its own USD, and this script runs inside Blender's Python.
"""

from __future__ import annotations

import json
import re
import resource
import sys
import time


def prim_path(obj) -> str:
    names = []
    while obj is not None:
        names.append(re.sub(r"\.\d{3,}$", "", obj.name))
        obj = obj.parent
    return "/" + "/".join(reversed(names))


def world(matrix, co) -> list[float]:
    v = matrix @ co
    return [float(v.x), float(v.y), float(v.z)]


def main(request_file: str, out_file: str) -> None:
    import bpy

    req = json.loads(open(request_file).read())
    wanted: dict[str, list[int]] = req.get("frames", {})
    step = int(req.get("vertex_step", 1))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    t0 = time.perf_counter()
    result = bpy.ops.wm.usd_import(filepath=req["stage"])
    seconds = time.perf_counter() - t0
    sc = bpy.context.scene
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    meshes = [o for o in bpy.data.objects if o.type == "MESH"]
    frames_of = {a.name: sorted(set(wanted.get(prim_path(a), wanted.get("*", [])))) for a in arms}
    deformed_by = {}
    for m in meshes:
        mods = [md.object.name for md in m.modifiers if md.type == "ARMATURE" and md.object is not None]
        deformed_by[m.name] = mods[0] if mods else None
    out_arms = {a.name: {"path": prim_path(a), "action": a.animation_data.action.name
                         if a.animation_data and a.animation_data.action else None,
                         "bones": [b.name for b in a.pose.bones], "heads": {}} for a in arms}
    out_meshes = {}
    for m in meshes:
        mat = m.material_slots[0].material if m.material_slots else None
        color = None
        if mat is not None and mat.node_tree is not None:
            for n in mat.node_tree.nodes:
                if n.type == "BSDF_PRINCIPLED":
                    color = [float(c) for c in n.inputs["Base Color"].default_value[:3]]
        out_meshes[m.name] = {"path": prim_path(m), "armature": deformed_by[m.name],
                              "material": mat.name if mat else None, "color": color,
                              "custom_normals": bool(m.data.has_custom_normals),
                              "smooth": bool(all(p.use_smooth for p in m.data.polygons)),
                              "vertices": len(m.data.vertices), "points": {}}
    for f in sorted({f for fs in frames_of.values() for f in fs}):
        sc.frame_set(f)
        dg = bpy.context.evaluated_depsgraph_get()
        for a in arms:
            if f in frames_of[a.name]:
                out_arms[a.name]["heads"][str(f)] = [world(a.matrix_world, b.head) for b in a.pose.bones]
        for m in meshes:
            arm = deformed_by[m.name]
            if arm is None or f not in frames_of.get(arm, []):
                continue
            ev = m.evaluated_get(dg)
            me = ev.to_mesh()
            verts = me.vertices
            out_meshes[m.name]["points"][str(f)] = [world(ev.matrix_world, verts[i].co)
                                                    for i in range(0, len(verts), step)]
            ev.to_mesh_clear()
    play = req.get("play", [])  # frames stepped through (depsgraph evaluation of every armature and mesh), timed
    t0 = time.perf_counter()
    for f in play:
        sc.frame_set(int(f))
    play_seconds = time.perf_counter() - t0
    report = {
        "result": sorted(result), "import_seconds": seconds, "play_frames": len(play), "play_seconds": play_seconds,
        "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "frame_start": sc.frame_start, "frame_end": sc.frame_end, "fps": sc.render.fps / sc.render.fps_base,
        "objects": len(bpy.data.objects), "actions": len(bpy.data.actions), "materials": len(bpy.data.materials),
        "armatures": out_arms, "meshes": out_meshes,
    }
    with open(out_file, "w") as fh:
        json.dump(report, fh)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
