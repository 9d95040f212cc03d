"""The codeless schema: generated files are fresh, registration works, fallbacks are authored."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

from helpers import synthetic_library
from pxr import Sdf

from usdinteract.usd import schema as S
from usdinteract.usd.library_io import write_library

SCHEMAS = Path(__file__).resolve().parents[1] / "schemas"


def _declared() -> dict[str, set[str]]:
    """Prim type -> property names, read from schema.usda itself."""
    layer = Sdf.Layer.FindOrOpen(str(SCHEMAS / "schema.usda"))
    out = {}
    for spec in layer.rootPrims:
        if spec.specifier == Sdf.SpecifierClass and spec.name.startswith("UsdInteract"):
            out[spec.name] = {p.name for p in spec.properties}
    return out


def test_generated_schema_is_fresh(tmp_path: Path) -> None:
    shutil.copy(SCHEMAS / "schema.usda", tmp_path)
    shutil.copy(SCHEMAS / "plugInfo.json", tmp_path)
    subprocess.run([sys.executable, "-m", "pxr.Usd.usdGenSchema", "-q", "schema.usda", "."],
                   cwd=tmp_path, check=True, capture_output=True)
    for name in ("generatedSchema.usda", "plugInfo.json"):
        assert (tmp_path / name).read_bytes() == (SCHEMAS / name).read_bytes(), (
            f"schemas/{name} is stale: run `make schema`")


def test_schema_declares_every_prim_type() -> None:
    declared = _declared()
    assert set(declared) == set(S.PRIM_TYPES)
    info = json.loads("\n".join(ln for ln in (SCHEMAS / "plugInfo.json").read_text().splitlines()
                                if not ln.lstrip().startswith("#")))
    types = info["Plugins"][0]["Info"]["Types"]
    assert {t["schemaIdentifier"] for t in types.values()} == set(S.PRIM_TYPES)
    assert all(t["schemaKind"] == "concreteTyped" for t in types.values())


def test_import_registers_schema_in_fresh_process() -> None:
    declared = _declared()
    code = (
        "import json, usdinteract\n"
        "from pxr import Usd\n"
        "reg = Usd.SchemaRegistry()\n"
        f"out = {{}}\n"
        f"for t in {sorted(declared)!r}:\n"
        "    d = reg.FindConcretePrimDefinition(t)\n"
        "    out[t] = sorted(d.GetPropertyNames()) if d else None\n"
        "s = Usd.Stage.CreateInMemory()\n"
        "p = s.DefinePrim('/U', 'UsdInteractActionUnit')\n"
        "out['_kind'] = p.GetAttribute('kind').Get()\n"
        "out['_key'] = p.GetAttribute('keyFrame').Get()\n"
        "print(json.dumps(out))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    got = json.loads(res.stdout.strip().splitlines()[-1])
    for t, props in declared.items():
        assert got[t] is not None, f"{t} not registered"
        assert props <= set(got[t]), f"{t} lacks {props - set(got[t])}"
    # Fallback values come from the schema definition, not from any authored opinion.
    assert got["_kind"] == "other"
    assert got["_key"] == -1


def test_library_root_lists_fallback_prim_types(tmp_path: Path) -> None:
    root = write_library(synthetic_library(), tmp_path / "LIB.usda")
    layer = Sdf.Layer.FindOrOpen(str(root))
    fallback = layer.pseudoRoot.GetInfo("fallbackPrimTypes")
    assert set(fallback) == set(S.PRIM_TYPES)
    assert all(list(v) == ["Scope"] for v in fallback.values())
