"""Any rig in: joint roles for studio naming conventions and for names that say nothing, role maps,
frame-rate independent segmentation, and libraries holding several skeletons.

The real Bandai takes are renamed into each convention here (the BVH text rewritten into tmp_path,
never copied into the repository): the roles must land on the same joints as on the original, and the
automatic units must not change.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation, Slerp

from usdinteract.actions.build import library_from_bvh, skeleton_groups
from usdinteract.actions.builtin_rig import builtin_skeleton
from usdinteract.actions.segment import propose_units
from usdinteract.cli import main
from usdinteract.errors import UsdInteractError
from usdinteract.motion.bvh import euler_to_quat, parse_bvh_text, read_bvh
from usdinteract.motion.roles import ROLES, infer_roles, name_parts, read_role_map, roles_from_names
from usdinteract.usd.library_io import read_library, write_library

# --- conventions -------------------------------------------------------------------------------
BANDAI = ["joint_Root", "Hips", "Spine", "Chest", "Neck", "Head",
          "Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L", "Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R",
          "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L", "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R"]


def _sided(centre: list[str], arm: list[str], leg: list[str], left: str, right: str) -> list[str]:
    """Names in Bandai order from per-side templates ('{s}' is the side token)."""
    return (centre + [a.format(s=left) for a in arm] + [a.format(s=right) for a in arm]
            + [g.format(s=left) for g in leg] + [g.format(s=right) for g in leg])


CONVENTIONS: dict[str, list[str]] = {
    "mixamo": _sided(["Armature", "mixamorig:Hips", "mixamorig:Spine", "mixamorig:Spine2", "mixamorig:Neck",
                      "mixamorig:Head"],
                     ["mixamorig:{s}Shoulder", "mixamorig:{s}Arm", "mixamorig:{s}ForeArm", "mixamorig:{s}Hand"],
                     ["mixamorig:{s}UpLeg", "mixamorig:{s}Leg", "mixamorig:{s}Foot", "mixamorig:{s}ToeBase"],
                     "Left", "Right"),
    "unreal": _sided(["root", "pelvis", "spine_01", "spine_05", "neck_01", "head"],
                     ["clavicle_{s}", "upperarm_{s}", "lowerarm_{s}", "hand_{s}"],
                     ["thigh_{s}", "calf_{s}", "foot_{s}", "ball_{s}"], "l", "r"),
    "character_creator": _sided(["CC_Base_BoneRoot", "CC_Base_Hip", "CC_Base_Waist", "CC_Base_Spine02",
                                 "CC_Base_NeckTwist01", "CC_Base_Head"],
                                ["CC_Base_{s}_Clavicle", "CC_Base_{s}_Upperarm", "CC_Base_{s}_Forearm",
                                 "CC_Base_{s}_Hand"],
                                ["CC_Base_{s}_Thigh", "CC_Base_{s}_Calf", "CC_Base_{s}_Foot", "CC_Base_{s}_ToeBase"],
                                "L", "R"),
    "humanik": _sided(["Reference", "Hips", "Spine", "Spine1", "Neck", "Head"],
                      ["{s}Shoulder", "{s}Arm", "{s}ForeArm", "{s}Hand"],
                      ["{s}UpLeg", "{s}Leg", "{s}Foot", "{s}ToeBase"], "Left", "Right"),
    "max_biped": _sided(["Bip01", "Bip01 Pelvis", "Bip01 Spine", "Bip01 Spine1", "Bip01 Neck", "Bip01 Head"],
                        ["Bip01 {s} Clavicle", "Bip01 {s} UpperArm", "Bip01 {s} Forearm", "Bip01 {s} Hand"],
                        ["Bip01 {s} Thigh", "Bip01 {s} Calf", "Bip01 {s} Foot", "Bip01 {s} Toe0"], "L", "R"),
    "smpl": _sided(["root", "pelvis", "spine1", "spine3", "neck", "head"],
                   ["{s}_collar", "{s}_shoulder", "{s}_elbow", "{s}_wrist"],
                   ["{s}_hip", "{s}_knee", "{s}_ankle", "{s}_foot"], "left", "right"),
    "smpl_short": _sided(["Root", "Pelvis", "Spine1", "Spine3", "Neck", "Head"],
                         ["{s}_Collar", "{s}_Shoulder", "{s}_Elbow", "{s}_Wrist"],
                         ["{s}_Hip", "{s}_Knee", "{s}_Ankle", "{s}_Foot"], "L", "R"),
    "rigify": _sided(["root", "DEF-spine", "DEF-spine.001", "DEF-spine.003", "DEF-spine.004", "DEF-spine.006"],
                     ["DEF-shoulder.{s}", "DEF-upper_arm.{s}", "DEF-forearm.{s}", "DEF-hand.{s}"],
                     ["DEF-thigh.{s}", "DEF-shin.{s}", "DEF-foot.{s}", "DEF-toe.{s}"], "L", "R"),
    "unity": _sided(["Root", "Hips", "Spine", "UpperChest", "Neck", "Head"],
                    ["{s}Shoulder", "{s}UpperArm", "{s}LowerArm", "{s}Hand"],
                    ["{s}UpperLeg", "{s}LowerLeg", "{s}Foot", "{s}Toes"], "Left", "Right"),
    "kinect": _sided(["Root", "SpineBase", "SpineMid", "SpineShoulder", "Neck", "Head"],
                     ["Clavicle{s}", "Shoulder{s}", "Elbow{s}", "Wrist{s}"],
                     ["Hip{s}", "Knee{s}", "Ankle{s}", "Foot{s}"], "Left", "Right"),
    "vroid": _sided(["Root", "J_Bip_C_Hips", "J_Bip_C_Spine", "J_Bip_C_UpperChest", "J_Bip_C_Neck", "J_Bip_C_Head"],
                    ["J_Bip_{s}_Shoulder", "J_Bip_{s}_UpperArm", "J_Bip_{s}_LowerArm", "J_Bip_{s}_Hand"],
                    ["J_Bip_{s}_UpperLeg", "J_Bip_{s}_LowerLeg", "J_Bip_{s}_Foot", "J_Bip_{s}_ToeBase"], "L", "R"),
    "advanced_skeleton": _sided(["Main", "Root_M", "Spine1_M", "Chest_M", "Neck_M", "Head_M"],
                                ["Scapula_{s}", "Shoulder_{s}", "Elbow_{s}", "Wrist_{s}"],
                                ["Hip_{s}", "Knee_{s}", "Ankle_{s}", "Toes_{s}"], "L", "R"),
    "meaningless": [f"j{i:03d}" for i in range(len(BANDAI))],
}
CLIPS = ("punch_normal_001", "kick_normal_001")
_JOINT_LINE = re.compile(r"^(\s*)(ROOT|JOINT)\s+(.+?)\s*$")


def renamed_bvh(text: str, names: dict[str, str]) -> str:
    """The BVH text with every ROOT/JOINT renamed by ``names`` (motion untouched)."""
    out = []
    for line in text.split("\n"):
        m = _JOINT_LINE.match(line)
        out.append(f"{m.group(1)}{m.group(2)} {names[m.group(3)]}" if m else line)
    return "\n".join(out)


def resampled_bvh(text: str, fps: float) -> str:
    """The BVH text at another frame rate: rotations slerped, positions interpolated, same duration."""
    data = parse_bvh_text(text)
    nf = data.motion.shape[0]
    src_t = np.arange(nf) * data.frame_time
    t = np.minimum(np.arange(int(round(src_t[-1] * fps)) + 1) / fps, src_t[-1])
    out = np.empty((t.size, data.motion.shape[1]))
    for joint, cols in zip(data.joints, data.channel_columns(), strict=True):
        rot = [col for c, col in zip(joint.channels, cols, strict=True) if c.lower().endswith("rotation")]
        for c, col in zip(joint.channels, cols, strict=True):
            if c.lower().endswith("position"):
                out[:, col] = np.interp(t, src_t, data.motion[:, col])
        if rot:
            axes = "".join(c[0].upper() for c in joint.channels if c.lower().endswith("rotation"))
            q = euler_to_quat(axes, data.motion[:, rot])
            out[:, rot] = Slerp(src_t, Rotation.from_quat(q))(t).as_euler(axes, degrees=True)
    body = "\n".join(" ".join(f"{v:.6g}" for v in row) for row in out)
    return f"{text[: text.index('MOTION')]}MOTION\nFrames: {t.size}\nFrame Time: {1.0 / fps:.7f}\n{body}\n"


def _units(clip) -> list[tuple]:
    return [(u.label, u.start, u.end, u.key_frame, u.effector) for u in propose_units(clip)]


@pytest.fixture(scope="module")
def originals(bandai_dir: Path) -> dict[str, tuple[str, object, list[tuple]]]:
    """clip -> (BVH text, clip, auto units) of the original Bandai takes."""
    out = {}
    for name in CLIPS:
        path = bandai_dir / f"dataset-1_{name}.bvh"
        clip = read_bvh(path)
        out[name] = (path.read_text(), clip, _units(clip))
    return out


# --- roles per convention -----------------------------------------------------------------------
@pytest.mark.parametrize("convention", sorted(CONVENTIONS))
def test_convention_roles_and_units_match_the_original(tmp_path: Path, originals, convention: str) -> None:
    names = CONVENTIONS[convention]
    assert len(set(names)) == len(BANDAI)
    for clip_name, (text, ref, ref_units) in originals.items():
        path = tmp_path / f"{clip_name}_{convention}.bvh"
        path.write_text(renamed_bvh(text, dict(zip(BANDAI, names, strict=True))))
        clip = read_bvh(path)
        assert clip.skeleton.joint_names == names
        assert clip.skeleton.roles == ref.skeleton.roles, convention
        assert set(ROLES) <= set(clip.skeleton.roles)
        assert _units(clip) == ref_units, (convention, clip_name)
    if convention != "meaningless":
        # the names alone tell every role: topology is not needed
        assert roles_from_names(names, ref.skeleton.parents) == ref.skeleton.roles


def test_original_units_found_strikes(originals) -> None:
    labels = [u[0] for u in originals["punch_normal_001"][2]]
    assert labels == ["jab"] * 5
    assert [u[0] for u in originals["kick_normal_001"][2]].count("high_kick") == 3


def test_auto_library_build_on_a_character_creator_take(tmp_path: Path, originals) -> None:
    """The issue's case: a CC rig found only the hips, so --auto found no strike at all."""
    text = originals["punch_normal_001"][0]
    bvh = tmp_path / "cc_punch.bvh"
    bvh.write_text(renamed_bvh(text, dict(zip(BANDAI, CONVENTIONS["character_creator"], strict=True))))
    lib = library_from_bvh([bvh], auto=True)
    assert [u.label for u in lib.units if u.clip == "cc_punch"] == ["jab"] * 5


@pytest.mark.parametrize(("name", "expected"), [
    ("mixamorig:LeftForeArm", ("forearm", "l")), ("mixamorig1:RightUpLeg", ("upleg", "r")),
    ("mixamorig_LeftShoulder", ("shoulder", "l")), ("mixamorig1_RightArm", ("arm", "r")),
    ("CC_Base_L_Thigh", ("thigh", "l")), ("thigh_r", ("thigh", "r")), ("DEF-upper_arm.L", ("upperarm", "l")),
    ("Bip01 R Calf", ("calf", "r")), ("Bip001 L Toe0", ("toe0", "l")), ("L_Ankle", ("ankle", "l")),
    ("KneeLeft", ("knee", "l")), ("lHand", ("hand", "l")), ("spine_03", ("spine03", None)),
    ("DEF-spine.003", ("spine003", None)), ("rig|Hips", ("hips", None)), ("LHipJoint", ("lhipjoint", None)),
    ("upperarm_twist_01_l", ("upperarmtwist01", "l")), ("DEF-thigh.L.001", ("thigh001", "l")),
    ("J_Bip_C_Hips", ("hips", None)), ("Spine1_M", ("spine1", None)), ("J_Bip_L_UpperArm", ("upperarm", "l")),
])
def test_name_parts(name: str, expected: tuple) -> None:
    assert name_parts(name) == expected


def test_mixamo_names_as_usd_writes_them_take_the_same_roles() -> None:
    """USD joint names cannot hold ':': 'mixamorig_LeftShoulder' is still the clavicle, 'mixamorig_LeftArm' the
    upper arm, as with the namespace."""
    parents = np.array([-1, 0, 1, 2, 3, 4] + [3, 6, 7, 8] + [3, 10, 11, 12] + [1, 14, 15, 16] + [1, 18, 19, 20])
    names = CONVENTIONS["mixamo"]
    usd_names = [n.replace(":", "_") for n in names]
    with_namespace = roles_from_names(names, parents)
    assert roles_from_names(usd_names, parents) == with_namespace
    assert usd_names[with_namespace["l_shoulder"]] == "mixamorig_LeftArm"


def test_twist_ik_and_share_bones_take_no_role() -> None:
    names = ["root", "pelvis", "thigh_l", "thigh_twist_01_l", "calf_l", "foot_l", "ik_foot_root", "ik_foot_l"]
    parents = np.array([-1, 0, 1, 2, 2, 4, 0, 6])
    r = roles_from_names(names, parents)
    assert r == {"hips": 1, "l_hip": 2, "l_knee": 4, "l_foot": 5}


# --- topology and rest pose alone ------------------------------------------------------------------
def _builtin_with_extras():
    """The built-in skeleton (T-ish stand facing +Z) plus fingers, arm twists, eyes and a jaw: 45 joints."""
    sk = builtin_skeleton()
    names, parents, offs = list(sk.joint_names), list(sk.parents), [list(o) for o in sk.offsets]

    def add(name: str, parent: str | int, off: list[float]) -> None:
        parents.append(names.index(parent) if isinstance(parent, str) else parent)
        names.append(name)
        offs.append(off)

    for side, sx in (("L", 1.0), ("R", -1.0)):
        for f in range(3):
            add(f"F{side}{f}a", f"Hand_{side}", [sx * 0.01 * (f - 1), -0.09, 0.0])
            add(f"F{side}{f}b", len(names) - 1, [0.0, -0.035, 0.0])
            add(f"F{side}{f}c", len(names) - 1, [0.0, -0.025, 0.0])
        add(f"Twist{side}", f"UpperArm_{side}", [0.0, -0.15, 0.0])
        add(f"Eye{side}", "Head", [sx * 0.03, 0.06, 0.08])
    add("Jaw", "Head", [0.0, -0.02, 0.06])
    add("JawEnd", len(names) - 1, [0.0, -0.03, 0.05])
    return names, np.array(parents), np.array(offs)


def test_topology_from_the_rest_offsets_alone() -> None:
    names, parents, offsets = _builtin_with_extras()
    ref = infer_roles(names, parents, offsets)
    assert set(ROLES) <= set(ref)
    blank = [f"bone{i}" for i in range(len(names))]
    assert infer_roles(blank, parents, offsets) == ref
    # mirrored (facing -Z, left at -X): left is still the character's left
    mirrored = offsets * np.array([-1.0, 1.0, -1.0])
    assert infer_roles(blank, parents, mirrored) == ref


def test_topology_leaves_non_humanoids_alone() -> None:
    chain = infer_roles(["a", "b", "c"], np.array([-1, 0, 1]), np.eye(3))
    assert chain == {"hips": 0}


def test_topology_follows_named_sides() -> None:
    """A rig naming only its hands: the rest comes from topology, on the sides the names say."""
    names, parents, offsets = _builtin_with_extras()
    blank = [f"bone{i}" for i in range(len(names))]
    blank[names.index("Hand_L")], blank[names.index("Hand_R")] = "hand_r", "hand_l"  # deliberately swapped
    r = infer_roles(blank, parents, offsets)
    assert r["l_hand"] == names.index("Hand_R") and r["l_elbow"] == names.index("LowerArm_R")


# --- role maps ------------------------------------------------------------------------------------
def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_role_map_overrides(tmp_path: Path, originals) -> None:
    text = originals["punch_normal_001"][0]
    bvh = tmp_path / "take.bvh"
    bvh.write_text(renamed_bvh(text, dict(zip(BANDAI, CONVENTIONS["meaningless"], strict=True))))
    # swap the arms on purpose, with a list of alternatives for one role
    roles = _write(tmp_path, "roles.toml", 'l_hand = ["nope", "j013"]\nr_hand = "j009"\nl_elbow = "j012"\n'
                   'r_elbow = "j008"\nl_shoulder = "j011"\nr_shoulder = "j007"\n')
    clip = read_bvh(bvh, roles=roles)
    assert clip.skeleton.roles["l_hand"] == 13 and clip.skeleton.roles["r_hand"] == 9
    assert clip.skeleton.roles["hips"] == 1 and clip.skeleton.roles["l_foot"] == 16
    half = _write(tmp_path, "half.toml", 'l_hand = "j013"\n')
    with pytest.raises(UsdInteractError, match=r"half.toml:1: role l_hand = 'j013' is not below l_elbow = 'j008'"):
        read_bvh(bvh, roles=half)
    lib = library_from_bvh([bvh], auto=True, roles=roles)
    assert {u.effector for u in lib.units if u.label in ("jab", "straight")} == {"r_hand"}


@pytest.mark.parametrize(("text", "line", "words"), [
    ('hips = "j001"\nl_hnd = "j009"\n', 2, ["unknown role 'l_hnd'", "l_hand"]),
    ('hips = 3\n', 1, ["role hips", "joint name"]),
    ('hips = "j001"\n\nhead = "Head"\n', 3, ["role head", "no joint 'Head'", "take.bvh"]),
    ('l_hand = "J009"\n', 1, ["no joint 'J009'", "close: j009"]),
    ('head = "j000"\n', 1, ["role head = 'j000' is not below hips = 'j001'"]),
    ('hips = [\n', 1, ["invalid TOML"]),
])
def test_role_map_errors_name_file_line_and_role(tmp_path: Path, originals, text: str, line: int,
                                                  words: list[str]) -> None:
    bvh = tmp_path / "take.bvh"
    bvh.write_text(renamed_bvh(originals["punch_normal_001"][0],
                               dict(zip(BANDAI, CONVENTIONS["meaningless"], strict=True))))
    roles = _write(tmp_path, "roles.toml", text)
    with pytest.raises(UsdInteractError) as info:
        read_bvh(bvh, roles=read_role_map(roles))
    msg = str(info.value)
    assert msg.startswith(f"{roles}:{line}: ") and "\n" not in msg, msg
    for w in words:
        assert w in msg, msg


def test_cli_roles_option(tmp_path: Path, originals) -> None:
    bvh = tmp_path / "take.bvh"
    bvh.write_text(renamed_bvh(originals["punch_normal_001"][0],
                               dict(zip(BANDAI, CONVENTIONS["meaningless"], strict=True))))
    good = _write(tmp_path, "roles.toml", 'hips = "j001"\n')
    out = tmp_path / "out" / "LIB.usda"
    res = CliRunner().invoke(main, ["library", "build", "--bvh", str(bvh), "--auto", "--roles", str(good),
                                    "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "5 units" in res.output
    bad = _write(tmp_path, "bad.toml", 'hips = "j001"\nl_foot = "Foot_L"\n')
    res = CliRunner().invoke(main, ["library", "build", "--bvh", str(bvh), "--auto", "--roles", str(bad),
                                    "-o", str(tmp_path / "out2" / "LIB.usda")])
    assert res.exit_code == 1 and "Traceback" not in res.output
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1 and f"{bad}:2: role l_foot: no joint 'Foot_L'" in err, err
    assert not (tmp_path / "out2").exists()


# --- frame rate -----------------------------------------------------------------------------------
JAB_PEAKS = [30, 71, 114, 156, 199]  # SOURCE.md, 30 fps


@pytest.mark.parametrize("fps", [60, 120])
def test_strikes_found_at_any_frame_rate(tmp_path: Path, originals, fps: int) -> None:
    text, _, ref_units = originals["punch_normal_001"]
    bvh = tmp_path / f"punch_{fps}.bvh"
    bvh.write_text(resampled_bvh(text, fps))
    # resampled back to the 30 fps library: the very units of the original
    at30 = read_bvh(bvh)
    assert at30.num_frames == 224
    assert [(u[0], u[3]) for u in _units(at30)] == [(u[0], u[3]) for u in ref_units]
    # a library at the source rate: the same strikes, at the same times
    native = read_bvh(bvh, fps=None)
    assert native.fps == fps
    units = _units(native)
    jabs = [u for u in units if u[0] == "jab"]
    assert len(units) == 5 and len(jabs) == 5 and {u[4] for u in jabs} == {"l_hand"}
    keys = np.array([u[3] for u in jabs]) * 30.0 / fps
    assert np.all(np.abs(keys - np.array([u[3] for u in ref_units])) <= 3.0), keys  # 0.1 s
    assert np.all(np.abs(keys - JAB_PEAKS) <= 5.0), keys


# --- several skeletons in one library ---------------------------------------------------------------
def _scaled_renamed(text: str, factor: float, prefix: str) -> str:
    """Every OFFSET and position channel scaled (an actor of another height), joints renamed."""
    head, motion = text.split("MOTION", 1)
    head = re.sub(r"OFFSET ([^\n]*)",
                  lambda m: "OFFSET " + " ".join(f"{float(v) * factor:g}" for v in m.group(1).split()), head)
    head = re.sub(r"(JOINT|ROOT) (\S+)", lambda m: f"{m.group(1)} {prefix}{m.group(2)}", head)
    lines = motion.strip("\n").split("\n")
    rows = np.array([ln.split() for ln in lines[2:]], dtype=float)
    rows = rows.reshape(len(rows), -1, 6)
    rows[:, :, :3] *= factor  # Bandai: every joint has 3 position then 3 rotation channels
    body = "\n".join(" ".join(f"{v:.6g}" for v in r) for r in rows.reshape(len(rows), -1))
    return f"{head}MOTION\n{lines[0]}\n{lines[1]}\n{body}\n"


def _with_finger(text: str) -> str:
    """A finger joint under Hand_L (3 rotation channels, zero): 23 joints."""
    head, motion = text.split("MOTION", 1)
    m = re.search(r"JOINT Hand_L\n(\s*)\{\n\s*OFFSET[^\n]*\n\s*CHANNELS[^\n]*\n", head)
    ind = m.group(1) + "  "
    finger = f"{ind}JOINT Finger_L\n{ind}{{\n{ind}  OFFSET 8 0 0\n{ind}  CHANNELS 3 Zrotation Xrotation Yrotation\n" \
             f"{ind}  End Site\n{ind}  {{\n{ind}    OFFSET 3 0 0\n{ind}  }}\n{ind}}}\n"
    head = head[: m.end()] + finger + head[m.end():]
    lines = motion.strip("\n").split("\n")
    rows = [ln.split() for ln in lines[2:]]
    at = 10 * 6  # Hand_L is the tenth joint, six channels each
    body = "\n".join(" ".join(r[:at] + ["0", "0", "0"] + r[at:]) for r in rows)
    return f"{head}MOTION\n{lines[0]}\n{lines[1]}\n{body}\n"


def test_library_of_several_skeletons(tmp_path: Path, originals) -> None:
    text = originals["punch_normal_001"][0]
    files = {"big": text, "small": _scaled_renamed(text, 0.9, "B_"), "finger": _with_finger(text)}
    paths = []
    for name, t in files.items():
        paths.append(tmp_path / f"{name}.bvh")
        paths[-1].write_text(t)
    lib = library_from_bvh(paths, auto=True)
    groups = skeleton_groups(lib.clips, lib.units)
    assert len(groups) == 3 and all(len(set(g) & set(files)) == 1 for g in groups)
    assert [lib.clips[c].skeleton.num_joints for c in files] == [22, 22, 23]
    by_clip = {c: [u for u in lib.units if u.clip == c] for c in files}
    assert all([u.label for u in us] == ["jab"] * 5 for us in by_clip.values())
    # each skeleton its own standard poses: a unit only ever follows units of its skeleton
    poses = [{p for u in lib.units if u.clip in g for p in (u.start_pose, u.end_pose)} for g in groups]
    assert not (poses[0] & poses[1]) and not (poses[0] & poses[2]) and not (poses[1] & poses[2])
    assert lib.units[0].start_pose == "pose_0"
    # the stage keeps every clip's skeleton
    root = write_library(lib, tmp_path / "lib" / "LIB.usda")
    back = read_library(root)
    for name, clip in lib.clips.items():
        a, b = clip.skeleton, back.clips[name].skeleton
        assert a.joint_names == b.joint_names and a.roles == b.roles
        assert np.allclose(a.offsets, b.offsets) and np.allclose(a.rest_translations, b.rest_translations)
    assert {u.name: (u.start_pose, u.end_pose) for u in back.units} == \
        {u.name: (u.start_pose, u.end_pose) for u in lib.units}
    assert set(back.poses) == set(lib.poses)


def test_usdskel_source_roles_from_motion_and_role_map(tmp_path: Path, originals) -> None:
    """A UsdSkel stage without the project's stored roles: roles from names, topology and its animation."""
    from pxr import Sdf

    from usdinteract.usd.skel_io import author_clip, read_usdskel
    from usdinteract.usd.stage import save_layer_as, set_layer_metadata

    bvh = tmp_path / "take.bvh"
    bvh.write_text(renamed_bvh(originals["punch_normal_001"][0],
                               dict(zip(BANDAI, CONVENTIONS["meaningless"], strict=True))))
    clip = read_bvh(bvh)
    layer = Sdf.Layer.CreateAnonymous(".usda")
    set_layer_metadata(layer, 30.0, default_prim="Take")
    _, skel_path, _ = author_clip(layer, "/Take", clip)
    spec = layer.GetPrimAtPath(skel_path)
    for prop in list(spec.properties):
        if prop.name.endswith(("roleNames", "roleJoints")):
            spec.RemoveProperty(prop)
    stage_path = tmp_path / "take.usda"
    save_layer_as(layer, stage_path)
    (back,) = read_usdskel(stage_path).values()
    assert back.skeleton.roles == originals["punch_normal_001"][1].skeleton.roles
    roles = _write(tmp_path, "roles.toml", 'neck = "j003"\n')
    (mapped,) = read_usdskel(stage_path, roles=roles).values()
    assert mapped.skeleton.roles["neck"] == 3 and "chest" not in mapped.skeleton.roles
    bad = _write(tmp_path, "bad.toml", 'neck = "Neck"\n')
    with pytest.raises(UsdInteractError, match=r"bad.toml:1: role neck: no joint 'Neck' in .*take.usda <"):
        read_usdskel(stage_path, roles=bad)


def test_a_pelvis_carrying_only_the_legs_is_not_the_hips() -> None:
    """Pelvis (legs) and Spine both hang off the root: the hips are the root, where both meet."""
    names, parents, offsets = _builtin_with_extras()
    # re-hang: new root 'COG' above; 'Pelvis' = old Hips carries the legs, the spine moves to the root
    names = ["COG"] + ["Pelvis" if n == "Hips" else n for n in names]
    parents = np.concatenate([[-1], parents + 1])
    parents[0 + 1] = 0
    spine = names.index("Spine")
    parents[spine] = 0
    offsets = np.vstack([[0.0, 0.98, 0.0], offsets])
    offsets[1] = 0.0
    r = infer_roles(names, parents, offsets)
    assert r["hips"] == 0 and r["spine"] == spine and r["l_hip"] == names.index("UpperLeg_L")


_PAIR_PATTERNS = """[defaults]
top_k = 2
r = [-0.3, 0.3, 3]
theta1 = [-0.35, 0.35, 3]
theta2 = [-0.35, 0.35, 3]
delay = [-0.3, 0.3, 5]

[[pattern]]
name = "jab_step_back"
sequence = [[1, "jab"], [2, "step_back"]]
"""


def test_pipeline_on_three_skeletons(tmp_path: Path, bandai_dir: Path, originals) -> None:
    """Two rigs (22 and 23 joints) and a smaller actor: patches pair any two, characters keep theirs, stages check."""
    from usdinteract import api
    from usdinteract.usd.patches_io import read_patches

    back = (bandai_dir / "dataset-1_walk-back_not-confident_001.bvh").read_text()
    punch = originals["punch_normal_001"][0]
    files = {"punch": punch, "small_punch": _scaled_renamed(punch, 0.9, ""), "finger_back": _with_finger(back),
             "back": back}
    bvh = []
    for name, text in files.items():
        bvh.append(tmp_path / f"{name}.bvh")
        bvh[-1].write_text(text)
    patterns = _write(tmp_path, "patterns.toml", _PAIR_PATTERNS)
    lib_path = tmp_path / "lib" / "LIB.usda"
    lib = api.build_library(lib_path, bvh=bvh, auto=True, progress=False)
    assert len(skeleton_groups(lib.clips, lib.units)) == 3
    api.build_patches(lib_path, patterns, workers=1, progress=False)
    api.connect(lib_path, progress=False)
    patches = read_patches(lib_path)
    group = {c: i for i, g in enumerate(skeleton_groups(lib.clips, lib.units)) for c in g}

    def skel(unit: str) -> int:
        return group[lib.unit(unit).clip]

    # each actor plays one skeleton; the two actors of a patch may be of two
    assert patches and all(len({skel(u) for u in a.units}) == 1 for p in patches for a in p.actors)
    assert any(skel(p.actors[0].units[0]) != skel(p.actors[1].units[0]) for p in patches)
    scene_path = tmp_path / "scene" / "SCENE.usda"
    scene = api.compose(lib_path, scene_path, characters=6, seconds=4, seed=0, progress=False).scene
    assert all(len({skel(s.unit) for s in ch.segments}) == 1 for ch in scene.characters)
    assert not [i for i in api.check(scene_path) if i.is_error]
    assert not [i for i in api.check(lib_path) if i.is_error]
