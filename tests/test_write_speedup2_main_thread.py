"""executors.run_tasks(here=True): this process's share runs on the calling thread (its memory already held, as in a
run of one), the pool fed from a thread; the results and the one-line errors as before."""

from __future__ import annotations

import os
import threading
import time

import pytest

from usdinteract.errors import UsdInteractError
from usdinteract.executors import run_tasks


def on_which_thread(task: tuple[int, float], shared: int) -> tuple[int, int, int]:
    time.sleep(task[1])
    return task[0] + shared, os.getpid(), threading.get_ident()


def fail_here(task: int, shared: int) -> int:
    if os.getpid() == shared:
        raise UsdInteractError(f"task {task} failed here")
    time.sleep(0.2)
    return task


@pytest.mark.parametrize("start_method", ["fork", "forkserver"])
def test_this_process_s_tasks_run_on_the_calling_thread(start_method):
    seen: list[int] = []
    out = run_tasks(on_which_thread, [(i, 0.2) for i in range(6)], 1, workers=2, here=True,
                    start_method=start_method, first_here=lambda: seen.append(threading.get_ident()))
    assert [r for r, _, _ in out] == [i + 1 for i in range(6)]
    here = [t for _, pid, t in out if pid == os.getpid()]
    assert here and set(here) == {threading.get_ident()}
    assert seen == [threading.get_ident()]
    assert len({pid for _, pid, _ in out}) == 2


def test_a_failure_here_is_the_run_s_error_and_the_pool_is_shut_down():
    with pytest.raises(UsdInteractError, match="failed here"):
        run_tasks(fail_here, list(range(4)), os.getpid(), workers=2, here=True, start_method="fork")
    assert not [t for t in threading.enumerate() if t.name.startswith("usdinteract-pool")]
