"""executors.run_tasks(here=True): this process is one of the workers beside a pool of one fewer; the same results
as one process, ``first_here`` before this process's first task; a failure on either side is the run's error,
raised once this process's task at hand has ended (a tiled write's thread saves into the write's folder)."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest
from helpers import kill_pool_once_a_tile_is_written

from usdinteract.errors import UsdInteractError
from usdinteract.executors import run_tasks


def where(task: tuple[int, float], shared: int) -> tuple[int, int]:
    time.sleep(task[1])
    return task[0] * task[0] + shared, os.getpid()


def fail_odd(task: int, shared: int) -> int:
    if task % 2:
        raise UsdInteractError(f"task {task} failed")
    return task


def die_in_a_worker(task: tuple[int, str], shared: int) -> int:
    """Kills a pool worker; here, sleeps and leaves a mark at its end."""
    if os.getpid() != shared:
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.5)
    Path(task[1]).write_text("done")
    return task[0]


@pytest.mark.parametrize(("workers", "n"), [(1, 5), (2, 1), (2, 2), (2, 7), (3, 7)])
def test_the_same_results_as_one_process_first_here_first(workers, n):
    calls: list[str] = []
    tasks = [(i, 0.05) for i in range(n)]
    out = run_tasks(where, tasks, 3, workers=workers, here=True, first_here=lambda: calls.append("first"))
    assert [r for r, _ in out] == [i * i + 3 for i in range(n)]
    assert calls == ["first"]


def test_this_process_and_the_pool_both_take_tasks():
    out = run_tasks(where, [(i, 0.3) for i in range(8)], 0, workers=2, here=True, start_method="fork")
    pids = {pid for _, pid in out}
    assert os.getpid() in pids and len(pids) == 2


def test_first_here_runs_before_this_process_takes_a_task():
    seen: list[int] = []

    def first() -> None:
        seen.append(len(seen))
        time.sleep(0.2)

    out = run_tasks(where, [(i, 0.0) for i in range(3)], 0, workers=2, here=True, first_here=first)
    assert seen == [0] and len(out) == 3


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_task_is_the_run_s_error(workers):
    with pytest.raises(UsdInteractError, match="task 1 failed|task 3 failed"):
        run_tasks(fail_odd, list(range(4)), None, workers=workers, here=True)


def test_a_failing_first_here_is_the_run_s_error():
    def first() -> None:
        raise UsdInteractError("the whole-scene layers failed")

    with pytest.raises(UsdInteractError, match="whole-scene"):
        run_tasks(where, [(i, 0.0) for i in range(3)], 0, workers=2, here=True, first_here=first)


def test_a_dead_worker_is_a_one_line_error_after_this_process_s_task(tmp_path):
    marks = [str(tmp_path / f"m{i}") for i in range(4)]
    with pytest.raises(UsdInteractError, match="a worker process died") as err:
        run_tasks(die_in_a_worker, list(enumerate(marks)), os.getpid(), workers=2, here=True, start_method="fork")
    assert "\n" not in str(err.value)
    # this process's task at hand ended before the error was raised: nothing still writes
    done = [m for m in marks if Path(m).exists()]
    time.sleep(0.6)
    assert [m for m in marks if Path(m).exists()] == done


def test_here_takes_no_follow_ups():
    with pytest.raises(ValueError, match="then"):
        run_tasks(where, [(0, 0.0)], 0, workers=2, here=True, then=lambda i, r: None)


KILLED = dict(characters=60, seconds=8.0, seed=2, arena=(30.0, 14.0), tile=14.0)   # 2 x 1 tiles


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="finds the pool's workers through Linux's /proc")
def test_a_pool_worker_killed_while_a_tiled_scene_is_written_leaves_no_partial_scene(tmp_path, builtin_connected):
    from usdinteract import api
    from usdinteract.usd.library_io import read_library
    from usdinteract.usd.scene_io import write_scene

    scene = api.compose(builtin_connected, tmp_path / "one" / "SCENE.usda", workers=1, progress=False,
                        **KILLED).scene
    lib = read_library(builtin_connected)
    root = tmp_path / "out" / "SCENE.usda"
    root.parent.mkdir()
    killed: list[int] = []
    stop = threading.Event()
    killer = threading.Thread(target=kill_pool_once_a_tile_is_written,
                              args=(root.parent, killed, stop, True))
    killer.start()
    try:
        write_scene(scene, lib, root, library_path=builtin_connected, workers=2)
    except UsdInteractError as err:
        message = str(err)
        assert "\n" not in message and "worker process died" in message and "untouched" in message, message
        assert not list(root.parent.glob("SCENE*")), "a partial scene"
    else:   # every tile was written before the kill landed: then the whole scene is there
        one = tmp_path / "one"
        assert {p.name: p.read_bytes() for p in root.parent.iterdir()} == \
            {p.name: p.read_bytes() for p in one.iterdir()}
    finally:
        stop.set()
        killer.join()


def test_first_here_needs_here_on_a_local_pool():
    with pytest.raises(ValueError, match="first_here"):
        run_tasks(where, [(0, 0.0), (1, 0.0)], 0, workers=2, first_here=lambda: None)
    with pytest.raises(ValueError, match="first_here"):
        run_tasks(where, [(0, 0.0)], 0, scheduler="tcp://127.0.0.1:1", here=True, first_here=lambda: None)
