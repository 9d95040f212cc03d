"""`check`: USD's validators plus the project's invariants on good and broken libraries."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import synthetic_library
from pxr import Sdf, UsdValidation

from usdinteract.usd.library_io import layer_path, write_library
from usdinteract.usd.validate import LAYER_METADATA, LIBRARY, check_stage, format_issues, register_validators


@pytest.fixture()
def lib_root(tmp_path: Path) -> Path:
    return write_library(synthetic_library(), tmp_path / "LIB.usda")


def _errors(root: Path):
    return [i for i in check_stage(root) if i.severity == "error"]


def _edit(path: Path, fn) -> None:
    layer = Sdf.Layer.FindOrOpen(str(path))
    fn(layer)
    assert layer.Save()


def test_good_library_has_no_errors(lib_root: Path) -> None:
    issues = check_stage(lib_root)
    assert [i for i in issues if i.severity == "error"] == [], format_issues(issues)
    assert format_issues([]) == "no issues"


def test_project_validators_are_usd_validators() -> None:
    names = register_validators()
    reg = UsdValidation.ValidationRegistry()
    for n in names:
        assert reg.HasValidator(n)
        assert not reg.GetOrLoadValidatorByName(n).GetMetadata().isSuite


def test_rel_to_missing_prim(lib_root: Path) -> None:
    def f(layer):
        layer.GetPrimAtPath("/Library/Actions/jab_1").relationships["startPose"].targetPathList.explicitItems = [
            "/Library/Actions/nope"]
    _edit(layer_path(lib_root, "actions"), f)
    errs = _errors(lib_root)
    hit = [i for i in errs if i.site == "/Library/Actions/jab_1" and "/Library/Actions/nope" in i.message]
    assert hit and hit[0].validator == LIBRARY, format_issues(errs)


def test_frame_range_outside_animation(lib_root: Path) -> None:
    _edit(layer_path(lib_root, "actions"),
          lambda layer: setattr(layer.GetAttributeAtPath("/Library/Actions/walk.endFrame"), "default", 40))
    errs = _errors(lib_root)
    hit = [i for i in errs if i.site == "/Library/Actions/walk" and "outside" in i.message]
    assert hit, format_issues(errs)
    assert "[0, 39]" in hit[0].message  # the animation's real sample range
    assert len(errs) == 1  # frame 39 (the last sample) was fine, 40 is the only problem


def test_key_frame_outside_range(lib_root: Path) -> None:
    _edit(layer_path(lib_root, "actions"),
          lambda layer: setattr(layer.GetAttributeAtPath("/Library/Actions/jab_1.keyFrame"), "default", 21))
    errs = _errors(lib_root)
    assert [i.site for i in errs] == ["/Library/Actions/jab_1"], format_issues(errs)


def test_missing_meters_per_unit(lib_root: Path) -> None:
    motion = layer_path(lib_root, "motion")
    _edit(motion, lambda layer: layer.pseudoRoot.ClearInfo("metersPerUnit"))
    errs = _errors(lib_root)
    hit = [i for i in errs if i.validator == LAYER_METADATA]
    assert len(hit) == 1 and str(motion) in hit[0].site and "metersPerUnit" in hit[0].message, format_issues(errs)
    # on the root layer USD's own stage metadata check fires as well
    _edit(lib_root, lambda layer: layer.pseudoRoot.ClearInfo("metersPerUnit"))
    errs = _errors(lib_root)
    assert {i.validator for i in errs} >= {LAYER_METADATA, "usdGeomValidators:StageMetadataChecker"}


def test_prim_typed_as_scope(lib_root: Path) -> None:
    _edit(layer_path(lib_root, "actions"),
          lambda layer: setattr(layer.GetPrimAtPath("/Library/Actions/walk"), "typeName", "Scope"))
    errs = _errors(lib_root)
    hit = [i for i in errs if i.site == "/Library/Actions/walk" and "expected UsdInteractActionUnit" in i.message]
    assert hit, format_issues(errs)


def test_unknown_file_raises(tmp_path: Path) -> None:
    from usdinteract.errors import UsdInteractError

    with pytest.raises(UsdInteractError, match="no such file"):
        check_stage(tmp_path / "nope.usda")
    bad = tmp_path / "bad.usda"
    bad.write_text("#usda 1.0\ndef Xform \"A\" {\n  float x = \n}\n")
    with pytest.raises(UsdInteractError) as e:
        check_stage(bad)
    assert str(bad) in str(e.value) and "\n" not in str(e.value)
