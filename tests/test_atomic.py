"""Nothing lost: multi-layer writes commit as a whole, dead runs' temp folders go, outputs never overwrite inputs,
pool workers die with their parent, a connectivity table older than its patches is refused."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import ROOT, assert_one_line_error, child_pids, copy_stage

from usdinteract import api
from usdinteract.atomic import TEMP_PREFIX, atomic_dir_outputs, recover_folder

TWO_PATTERNS = """
[[pattern]]
name = "jab_hit_head"
sequence = [[1, "jab"], [2, "hit_head"]]

[[pattern]]
name = "straight_dodge"
sequence = [[1, "straight"], [2, "dodge"]]
"""
CLI = [sys.executable, "-m", "usdinteract.cli"]


def _hashes(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def _temp_dirs(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if p.name.startswith(TEMP_PREFIX)]


@pytest.fixture
def small_library(tmp_path, builtin_library) -> Path:
    """A copy of the built-in library with the patches of two patterns (top 3) and their connectivity."""
    lib = copy_stage(builtin_library, tmp_path / "base")
    pats = tmp_path / "two.toml"
    pats.write_text(TWO_PATTERNS)
    api.build_patches(lib, pats, workers=1, progress=False)
    api.connect(lib, progress=False)
    return lib


def _killed_run(lib: Path, step: int, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "USDINTERACT_TEST_KILL_AT": str(step)}
    return subprocess.run([*CLI, *args], env=env, capture_output=True, text=True, cwd=lib.parent, timeout=300)


def test_killed_patches_write_leaves_old_or_new_set(tmp_path, small_library):
    pats = tmp_path / "two.toml"
    new_dir = tmp_path / "new"
    shutil.copytree(small_library.parent, new_dir)
    api.build_patches(new_dir / "LIB.usda", pats, top_k=1, workers=1, progress=False)
    old, new = _hashes(small_library.parent), _hashes(new_dir)
    assert old != new
    for step in range(5):  # 0: before the switch; 1..3: after each of the three renames (anim, patches, root)
        run_dir = tmp_path / f"k{step}"
        shutil.copytree(small_library.parent, run_dir)
        lib = run_dir / "LIB.usda"
        r = _killed_run(lib, step, "patches", "build", str(lib), "--patterns", str(pats), "--top", "1",
                        "--workers", "1")
        if step <= 3:
            assert r.returncode == 137, (step, r.stderr)
            assert _temp_dirs(run_dir), step  # the dead run's journal is still there
        issues = api.check(lib)  # the reader finishes the committed set first
        assert not _temp_dirs(run_dir)
        got = _hashes(run_dir)
        assert got == (old if step == 0 else new), step
        # the new set holds other patches than its (old) connectivity table: exactly that is reported
        errors = {i.message for i in issues if i.is_error}
        assert all("connectivity" in m and "rebuild" in m for m in errors), errors
        assert bool(errors) == (step != 0)


def test_stale_temp_folders_of_dead_runs_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    stale = tmp_path / f"{TEMP_PREFIX}{pid}-abc"
    (stale / "new").mkdir(parents=True)
    (stale / "new" / "a.txt").write_text("uncommitted")
    committed = tmp_path / f"{TEMP_PREFIX}{pid}-def"
    (committed / "new").mkdir(parents=True)
    (committed / "new" / "b.txt").write_text("committed")
    (committed / "COMMIT").touch()
    mine = tmp_path / f"{TEMP_PREFIX}{os.getpid()}-ghi"
    mine.mkdir()
    with atomic_dir_outputs([tmp_path / "c.txt"]) as tmp:
        tmp[tmp_path / "c.txt"].write_text("c")
    assert not stale.exists() and not committed.exists() and mine.exists()
    assert not (tmp_path / "a.txt").exists()
    assert (tmp_path / "b.txt").read_text() == "committed"
    assert (tmp_path / "c.txt").read_text() == "c"
    mine.rmdir()
    recover_folder(tmp_path)


def test_exception_before_commit_touches_nothing(tmp_path):
    (tmp_path / "a.txt").write_text("old")
    with pytest.raises(RuntimeError), atomic_dir_outputs([tmp_path / "a.txt", tmp_path / "b.txt"]) as tmp:
        tmp[tmp_path / "a.txt"].write_text("new")
        raise RuntimeError("boom")
    assert (tmp_path / "a.txt").read_text() == "old" and not (tmp_path / "b.txt").exists()
    assert not _temp_dirs(tmp_path)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_pool_workers_die_with_parent(tmp_path, builtin_library, sig):
    lib = copy_stage(builtin_library, tmp_path / "lib")
    proc = subprocess.Popen([*CLI, "patches", "build", str(lib), "--patterns",
                             str(ROOT / "examples" / "builtin" / "patterns.toml"), "--workers", "2"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        kids: list[int] = []
        while time.monotonic() < deadline and len(kids) < 2:
            time.sleep(0.2)
            kids = [k for k in child_pids(proc.pid) if _alive(k)]
        assert len(kids) >= 2, "the pool never started"
        proc.send_signal(sig)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(k) for k in kids):
            time.sleep(0.1)
        assert not any(_alive(k) for k in kids)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_compose_refuses_a_stale_connectivity_table(tmp_path, small_library):
    from click.testing import CliRunner

    from usdinteract.cli import main

    api.build_patches(small_library, tmp_path / "two.toml", top_k=1, workers=1, progress=False)
    r = CliRunner().invoke(main, ["compose", str(small_library), "-o", str(tmp_path / "s" / "S.usda"),
                                  "--characters", "2", "--seconds", "1"])
    assert_one_line_error(r, "LIB.usda", "usdinteract connect")
    assert not (tmp_path / "s" / "S.usda").exists()
    api.connect(small_library, progress=False)
    assert not [i for i in api.check(small_library) if i.is_error]
