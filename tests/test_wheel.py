"""An installed (non-editable) package runs the demo from any folder: what it needs ships in the wheel.

The wheel is built from a copy of the source tree (``pip wheel --no-deps``, the build backend from
pyproject's ``[build-system]`` in pip's isolated build env, cached after the first run) and installed into
a fresh venv: ``python -m venv --without-pip`` plus this venv's pip driving it (``pip --python``), with
``--no-compile``, which takes the install from about 45 s to about 15 s with a warm pip cache. The fresh venv
resolves the wheel's own dependencies from the package index, so a missing or wrong dependency shows here.
The demo then runs with small settings from a folder outside the source tree, with no PYTHONPATH. Skipped,
saying why, when the index cannot be reached.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from helpers import ROOT

SOURCES = ("pyproject.toml", "README.md", "usdinteract", "schemas", "examples")
NETWORK = ("Could not find a version", "No matching distribution", "Failed to establish a new connection",
           "Temporary failure in name resolution", "Network is unreachable", "ProxyError")


def _pip(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, "-m", "pip", *args], cwd=cwd, capture_output=True, text=True, timeout=900)
    if r.returncode != 0 and any(n in r.stdout + r.stderr for n in NETWORK):
        pytest.skip(f"the package index cannot be reached: {(r.stderr.strip().splitlines() or [''])[-1]}")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r


def test_wheel_install_runs_the_demo_from_any_folder(tmp_path):
    src = tmp_path / "src"
    for name in SOURCES:
        p = ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            src.mkdir(exist_ok=True)
            shutil.copyfile(p, src / name)
    _pip("wheel", "-q", "--no-deps", "-w", str(tmp_path / "dist"), str(src), cwd=tmp_path)
    wheel = next((tmp_path / "dist").glob("usdinteract-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert "usdinteract/examples/builtin/patterns.toml" in names
    # every package of the source tree ships (pyproject lists them by hand)
    packages = sorted(str(f.parent.relative_to(ROOT)) for f in (ROOT / "usdinteract").rglob("__init__.py"))
    assert [p for p in packages if f"{p}/__init__.py" not in names] == [], names
    assert "usdinteract/schemas/plugInfo.json" in names and "usdinteract/schemas/generatedSchema.usda" in names

    venv = tmp_path / "fresh"
    subprocess.run([sys._base_executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    _pip("--python", str(py), "install", "-q", "--no-compile", str(wheel), cwd=tmp_path)
    shutil.rmtree(src)  # nothing may come from a source tree

    run = tmp_path / "elsewhere"
    run.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    where = subprocess.run([str(py), "-c", "import usdinteract, usdinteract.api as a; print(usdinteract.__file__);"
                            " print(a.EXAMPLES)"], cwd=run, env=env, capture_output=True, text=True, check=True)
    module, examples = where.stdout.split()
    assert Path(module).is_relative_to(venv) and Path(examples).is_relative_to(venv), where.stdout
    demo = subprocess.run([str(venv / "bin" / "usdinteract"), "demo", "-o", "out", "--characters", "6",
                           "--seconds", "2"], cwd=run, env=env, capture_output=True, text=True, timeout=900)
    assert demo.returncode == 0, demo.stdout[-3000:] + demo.stderr[-3000:]
    assert demo.stdout.count("0 errors") == 3, demo.stdout  # library, connected library and scene all check
    out = run / "out"
    for f in ("library/LIB.usda", "scene/SCENE.usda", "preview/scene/preview.gif", "preview/scene/sheet.png"):
        assert (out / f).is_file(), f
