"""executors.run_tasks follow-ups (``then``): a task's follow-up runs on the same workers, its result paired with
the task's; the same results in one process and in a pool; a failing or killed follow-up is a one-line error."""

from __future__ import annotations

import os
import signal

import pytest

from usdinteract.errors import UsdInteractError
from usdinteract.executors import run_tasks


def square(task: int, shared: int) -> int:
    return task * task + shared


def describe(task: tuple[int, int], shared: int) -> str:
    return f"{task[0]}->{task[1]} (+{shared}, pid {os.getpid()})"


def fail(task: int, shared: int) -> None:
    raise UsdInteractError(f"follow-up of {task} failed")


def die(task: int, shared: int) -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def _then_even(i: int, result: int):
    """A follow-up for even tasks only, built from the task's result."""
    return (describe, (i, result)) if i % 2 == 0 else None


def _strip_pid(out: list) -> list:
    return [(r[0], r[1].split(", pid")[0]) if isinstance(r, tuple) else r for r in out]


@pytest.mark.parametrize("workers", [1, 2])
def test_follow_ups_pair_with_their_tasks_results(workers):
    out = run_tasks(square, list(range(6)), 10, workers=workers, then=_then_even)
    assert _strip_pid(out) == [(10, "0->10 (+10"), 11, (14, "2->14 (+10"), 19, (26, "4->26 (+10"), 35]


def test_follow_ups_run_in_the_pool_not_here():
    out = run_tasks(square, list(range(4)), 0, workers=2, then=_then_even)
    pids = {int(r[1].split("pid ")[1].rstrip(")")) for r in out if isinstance(r, tuple)}
    assert pids and os.getpid() not in pids


def test_then_sees_every_result_once_in_task_order_per_result():
    seen: list[tuple[int, int]] = []

    def then(i, result):
        seen.append((i, result))

    out = run_tasks(square, list(range(5)), 1, workers=2, then=then)
    assert out == [1, 2, 5, 10, 17]   # no follow-up: plain results
    assert sorted(seen) == [(i, i * i + 1) for i in range(5)]


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_follow_up_is_the_run_s_error(workers):
    with pytest.raises(UsdInteractError, match="follow-up of 3 failed"):
        run_tasks(square, [1, 2], 0, workers=workers, then=lambda i, r: (fail, r + 2) if i == 0 else None)


def test_a_follow_up_whose_worker_dies_is_a_one_line_error():
    with pytest.raises(UsdInteractError) as err:
        run_tasks(square, [1, 2, 3], 0, workers=2, then=lambda i, r: (die, r) if i == 1 else None,
                  desc="test tasks", what="the test output")
    msg = str(err.value)
    assert "\n" not in msg and "worker process died" in msg and "the test output is untouched" in msg
