"""The error corpus (issue 12): every bad input, option and cluster a new user tried gives exit status 1, one
line naming the file or option, no traceback, and writes nothing (inputs and outputs byte for byte as before).

Inputs are in ``tests/corpus/``; those that need a built library (a truncated ``.usdc``, a layer with a value of
the wrong type, a stale connectivity table, a library ``check`` rejects) are made from a copy of the built-in
library once per process (``work``).
"""

from __future__ import annotations

import hashlib
import re
import shutil
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from click.testing import CliRunner
from helpers import BUILTIN_PATTERNS_FILE, DATA, TESTS, copy_stage

from usdinteract import api
from usdinteract.cli import main
from usdinteract.patches.patterns import read_patterns

CORPUS = TESTS / "corpus"
TAKE = DATA / "bvh" / "humanoid_cm.bvh"
TWO_PATTERNS = '[[pattern]]\nname = "jab_hit_head"\nsequence = [[1, "jab"], [2, "hit_head"]]\n' \
               '[[pattern]]\nname = "straight_dodge"\nsequence = [[1, "straight"], [2, "dodge"]]\n'


@pytest.fixture(scope="module")
def pristine(tmp_path_factory, builtin_connected) -> Path:
    """A folder: ``lib`` (the connected built-in library), its broken variants, a BVH take."""
    w = tmp_path_factory.mktemp("corpus")
    lib = copy_stage(builtin_connected, w / "lib")
    shutil.copyfile(TAKE, w / "take.bvh")
    (w / "trunc.usdc").write_bytes((lib.parent / "LIB_motion.usdc").read_bytes()[:2000])
    wrong = copy_stage(lib, w / "wrongtype")
    actions = wrong.parent / "LIB_actions.usda"
    actions.write_text(re.sub(r"int endFrame = \d+", 'int endFrame = "x"', actions.read_text(), count=1))
    bad = copy_stage(lib, w / "badkey")
    actions = bad.parent / "LIB_actions.usda"
    actions.write_text(re.sub(r"int keyFrame = \d+", "int keyFrame = 99999", actions.read_text(), count=1))
    stale = copy_stage(lib, w / "stale")
    (w / "two.toml").write_text(TWO_PATTERNS)
    api.build_patches(stale, w / "two.toml", top_k=1, workers=1, progress=False)
    return w


@pytest.fixture
def work(pristine, tmp_path) -> Path:
    """This case's own copy of ``pristine`` (a case that overwrote an input must not spoil the next one)."""
    return Path(shutil.copytree(pristine, tmp_path / "work"))


@pytest.fixture(scope="module")
def no_worker_cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=":0", host="127.0.0.1") as c:
        yield c


@pytest.fixture(scope="module")
def one_worker_cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  host="127.0.0.1") as c:
        yield c


@dataclass(frozen=True)
class Case:
    argv: Callable[[Path], list[str]]
    needles: tuple[str, ...]


def _lib(w: Path, name: str = "lib") -> str:
    return str(w / name / "LIB.usda")


def _compose(*extra: str) -> Callable[[Path], list[str]]:
    return lambda w: ["compose", _lib(w), "-o", str(w / "out" / "S.usda"), "--characters", "2", "--seconds", "1",
                      *extra]


def _patterns(name: str, *extra: str) -> Callable[[Path], list[str]]:
    return lambda w: ["patches", "build", _lib(w), "--patterns", str(CORPUS / name), "--workers", "1", *extra]


CASES: dict[str, Case] = {
    # 4. nothing lost: an output over an input, a stale derived layer
    "compose_over_library_root": Case(lambda w: ["compose", _lib(w), "-o", _lib(w)], ("LIB.usda", "overwrite")),
    "compose_over_actions_layer": Case(lambda w: ["compose", _lib(w), "-o", str(w / "lib" / "LIB_actions.usda")],
                                       ("LIB_actions.usda", "overwrite")),
    "export_over_library_root": Case(lambda w: ["patches", "export", _lib(w), "jab_hit_head_0", "-o", _lib(w)],
                                     ("LIB.usda", "overwrite")),
    "export_over_anim_layer": Case(lambda w: ["patches", "export", _lib(w), "jab_hit_head_0", "-o",
                                              str(w / "lib" / "LIB_patches_anim.usdc")], ("overwrite",)),
    "write_annotations_over_take": Case(lambda w: ["library", "build", "--bvh", str(w / "take.bvh"), "--auto",
                                                   "--write-annotations", str(w / "take.bvh"), "-o",
                                                   str(w / "out" / "LIB.usda")], ("take.bvh", "overwrite")),
    "preview_over_library_root": Case(lambda w: ["preview", _lib(w), "-o", _lib(w)], ("LIB.usda", "overwrite")),
    "compose_stale_connectivity": Case(lambda w: ["compose", _lib(w, "stale"), "-o", str(w / "out" / "S.usda"),
                                                  "--characters", "2", "--seconds", "1"],
                                       ("LIB.usda", "usdinteract connect")),
    # 5. bounded work
    "patterns_huge_range": Case(_patterns("patterns_huge_range.toml"), ("patterns_huge_range.toml", "'r'")),
    "patterns_huge_grid": Case(_patterns("patterns_huge_grid.toml"), ("patterns_huge_grid.toml", "GB")),
    "preview_huge_size": Case(lambda w: ["preview", _lib(w), "-o", str(w / "out"), "--size", "30000x30000"],
                              ("--size", "GB")),
    "compose_huge_crowd": Case(lambda w: ["compose", _lib(w), "-o", str(w / "out" / "S.usda"),
                                          "--characters", "10000000"], ("--characters", "GB")),
    # 6. one-line errors
    "fps_zero": Case(lambda w: ["library", "build", "--bvh", str(w / "take.bvh"), "--auto", "--fps", "0", "-o",
                                str(w / "out" / "LIB.usda")], ("--fps",)),
    "units_zero": Case(lambda w: ["library", "build", "--bvh", str(w / "take.bvh"), "--auto", "--units", "0", "-o",
                                  str(w / "out" / "LIB.usda")], ("--units",)),
    "seconds_nan": Case(lambda w: ["compose", _lib(w), "-o", str(w / "out" / "S.usda"), "--seconds", "nan"],
                        ("--seconds",)),
    "arena_tiny": Case(_compose("--arena", "0.01,0.01"), ("--arena",)),
    "seed_negative": Case(_compose("--seed", "-1"), ("--seed",)),
    "seed_too_large": Case(_compose("--seed", "2147483648"), ("--seed",)),
    "weights_nan": Case(_compose("--weights", "nan,1000,10000"), ("--weights",)),
    "prefer_nan": Case(_compose("--prefer", "jab=nan"), ("--prefer",)),
    "tolerance_nan": Case(lambda w: ["connect", _lib(w), "--r-tolerance", "nan"], ("--r-tolerance",)),
    "patterns_not_a_table": Case(_patterns("patterns_not_a_table.toml"), ("patterns_not_a_table.toml:2",)),
    "patterns_top_k_true": Case(_patterns("patterns_top_k_true.toml"), ("patterns_top_k_true.toml", "top_k")),
    "patterns_nan_weight": Case(_patterns("patterns_nan_weight.toml"), ("patterns_nan_weight.toml", "contact")),
    "patterns_nan_range": Case(_patterns("patterns_nan_range.toml"), ("patterns_nan_range.toml", "'r'")),
    "annotations_clip_list": Case(lambda w: ["library", "build", "--annotations",
                                             str(CORPUS / "annotations_clip_list.toml"), "-o",
                                             str(w / "out" / "LIB.usda")], ("annotations_clip_list.toml:2",)),
    "annotations_binary": Case(lambda w: ["library", "build", "--annotations", str(CORPUS / "annotations_binary.toml"),
                                          "-o", str(w / "out" / "LIB.usda")], ("annotations_binary.toml",)),
    "info_png": Case(lambda w: ["info", str(CORPUS / "image.png")], ("image.png", "not a USD file")),
    "check_png": Case(lambda w: ["check", str(CORPUS / "image.png")], ("image.png", "not a USD file")),
    "check_truncated_usdc": Case(lambda w: ["check", str(w / "trunc.usdc")], ("trunc.usdc", "truncated")),
    "info_truncated_usdc": Case(lambda w: ["info", str(w / "trunc.usdc")], ("trunc.usdc", "truncated")),
    "info_wrong_value_type": Case(lambda w: ["info", _lib(w, "wrongtype")], ("LIB_actions.usda", "endFrame")),
    "check_wrong_value_type": Case(lambda w: ["check", _lib(w, "wrongtype")], ("LIB_actions.usda", "endFrame")),
    "compose_wrong_value_type": Case(lambda w: ["compose", _lib(w, "wrongtype"), "-o", str(w / "out" / "S.usda")],
                                     ("LIB_actions.usda", "endFrame")),
    "connect_wrong_value_type": Case(lambda w: ["connect", _lib(w, "wrongtype")], ("LIB_actions.usda", "endFrame")),
    "export_wrong_value_type": Case(lambda w: ["patches", "export", _lib(w, "wrongtype"), "jab_hit_head_0", "-o",
                                               str(w / "out" / "P.usda")], ("LIB_actions.usda", "endFrame")),
    "compose_library_check_rejects": Case(lambda w: ["compose", _lib(w, "badkey"), "-o", str(w / "out" / "S.usda")],
                                          ("LIB.usda", "keyFrame")),
    "dask_garbage_address": Case(lambda w: ["patches", "build", _lib(w), "--patterns", str(BUILTIN_PATTERNS_FILE),
                                            "--scheduler", "garbage"], ("--scheduler",)),
    "dask_unreachable": Case(lambda w: ["patches", "build", _lib(w), "--patterns", str(BUILTIN_PATTERNS_FILE),
                                        "--scheduler", "tcp://127.0.0.1:9"], ("--scheduler", "tcp://127.0.0.1:9")),
}


def _snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def run_case(argv: list[str], work: Path) -> tuple[object, dict, dict]:
    before = _snapshot(work)
    result = CliRunner().invoke(main, argv)
    return result, before, _snapshot(work)


def assert_clean_failure(result, before: dict, after: dict, needles: tuple[str, ...]) -> None:
    """Exit 1, one stderr line naming every needle, no traceback (no exception escaped), nothing written."""
    exc = result.exception
    assert exc is None or isinstance(exc, SystemExit), f"traceback: {type(exc).__name__}: {exc}"
    assert result.exit_code == 1, (result.exit_code, result.stdout, result.stderr)
    # progress bars (tqdm: "NN%|") are progress, not messages
    lines = [ln for ln in result.stderr.strip().splitlines() if ln.strip() and not re.search(r"\d+%\|", ln)]
    assert len(lines) == 1, result.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    assert after == before, "files changed: " + ", ".join(sorted(set(after.items()) ^ set(before.items()))[:5])


@pytest.mark.parametrize("name", list(CASES))
def test_corpus_case(name, work):
    case = CASES[name]
    result, before, after = run_case(case.argv(work), work)
    assert_clean_failure(result, before, after, case.needles)


def test_dask_no_workers(work, no_worker_cluster):
    result, before, after = run_case(["patches", "build", _lib(work), "--patterns", str(BUILTIN_PATTERNS_FILE),
                                      "--scheduler", no_worker_cluster.scheduler_address], work)
    assert_clean_failure(result, before, after, ("--scheduler", "no workers"))


def test_dask_lost_single_worker(work, one_worker_cluster):
    timer = threading.Timer(1.0, lambda: one_worker_cluster.scale(0))
    timer.start()
    try:
        result, before, after = run_case(["patches", "build", _lib(work), "--patterns", str(BUILTIN_PATTERNS_FILE),
                                          "--scheduler", one_worker_cluster.scheduler_address], work)
    finally:
        timer.cancel()
    assert_clean_failure(result, before, after, ("--scheduler",))


def test_annotation_file_fps_applies(work, tmp_path):
    """``[library] fps`` of the annotation file is the library's rate when --fps is not given."""
    out = tmp_path / "LIB.usda"
    result = CliRunner().invoke(main, ["library", "build", "--annotations", str(CORPUS / "annotations_fps24.toml"),
                                       "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert api.info(out)["fps"] == 24.0


@pytest.fixture
def nanny_cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  host="127.0.0.1") as c:
        yield c


def test_dask_worker_restarted_by_its_nanny_is_retried(tmp_path, builtin_library, nanny_cluster):
    """A worker killed mid-run and restarted by its nanny: the lost chunks run again, the build succeeds."""
    import os
    import signal

    from distributed import Client

    lib = copy_stage(builtin_library, tmp_path / "lib")
    with Client(nanny_cluster.scheduler_address, set_as_default=False) as client:
        client.wait_for_workers(1, timeout=30)
        pids = list(client.run(os.getpid).values())
    timer = threading.Timer(1.5, lambda: [os.kill(p, signal.SIGKILL) for p in pids])
    timer.start()
    try:
        result = CliRunner().invoke(main, ["patches", "build", str(lib), "--patterns", str(BUILTIN_PATTERNS_FILE),
                                           "--scheduler", nanny_cluster.scheduler_address])
    finally:
        timer.cancel()
    assert result.exit_code == 0, (result.exception, result.stderr)
    assert len(api.info(lib)["patches"]["by_pattern"]) == len(read_patterns(BUILTIN_PATTERNS_FILE))
    with Client(nanny_cluster.scheduler_address, set_as_default=False) as client:
        assert set(client.run(os.getpid).values()).isdisjoint(pids)  # the worker was killed and restarted
