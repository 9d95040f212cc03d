"""Run independent tasks in this process, a local process pool or on a Dask cluster, results in task order.

One entry point, :func:`run_tasks` (``fn(task, shared)`` per task): the
tiles of a composition and their layers use it; the patch search
(``patches.generate``) runs its own loop over the same client and pool
hardening. ``shared`` (the library,
patches, table...) travels once per worker — a pool worker's initializer
installs it, Dask scatters it to every worker — not once per task. What a
task returns depends only on the task and ``shared``, so whichever executor
runs it the results are the same. The Dask client and the pool's hardening
(workers die with their parent, SIGTERM ends them, a lost Dask worker's
task is submitted again) live here once for both.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import (
    FIRST_COMPLETED,
    Executor,
    Future,
    ProcessPoolExecutor,
    ThreadPoolExecutor,
    wait,
)
from concurrent.futures.process import BrokenProcessPool
from functools import partial
from typing import Any

from tqdm import tqdm

from .errors import UsdInteractError

DASK_TIMEOUT = 5.0
"""Seconds to reach a Dask scheduler, to wait for its first worker, or without any worker while running."""
DASK_RETRIES = 3
"""Times a task lost with its worker (a nanny restarts it) is submitted again."""

_SHARED: Any = None   # what a pool worker's initializer installed (unused in the parent and on Dask)


def available_cpus() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def check_workers(workers: int | None) -> int:
    """``workers`` (None: the machine's cores) as a count of at least 1, else a one-line error naming --workers."""
    if workers is None:
        return available_cpus()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise UsdInteractError(f"--workers must be a whole number of at least 1, got {workers!r}")
    return workers


def one_line(err: BaseException) -> str:
    """An exception's message on one line (its type name when it has none)."""
    return " ".join(str(err).split()) or type(err).__name__


def dask_client(address: str):
    """A client of the scheduler at ``address`` with at least one worker, else a one-line error within seconds."""
    from distributed import Client

    if not isinstance(address, str) or ("://" not in address and ":" not in address):
        raise UsdInteractError(f"--scheduler {address!r}: expected a Dask scheduler address like tcp://host:8786")
    try:
        client = Client(address, set_as_default=False, timeout=DASK_TIMEOUT)
    except Exception as err:  # noqa: BLE001 - OSError, TimeoutError, ValueError from comms: all one line
        raise UsdInteractError(f"--scheduler {address}: cannot reach a Dask scheduler ({type(err).__name__}: "
                               f"{one_line(err)})") from None
    try:
        client.wait_for_workers(1, timeout=DASK_TIMEOUT)
    except Exception:  # noqa: BLE001 - distributed raises TimeoutError (its own or asyncio's)
        client.close()
        raise UsdInteractError(f"--scheduler {address}: the scheduler has no workers "
                               f"(none joined within {DASK_TIMEOUT:g} s)") from None
    return client


def scatter_shared(client, shared: Any):
    """``shared`` on every worker (one future), retried while a restarting worker comes back."""
    for attempt in range(DASK_RETRIES + 1):
        try:
            client.wait_for_workers(1, timeout=DASK_TIMEOUT)
            return client.scatter([shared], broadcast=True)[0]   # a list: the object travels whole, one future
        except Exception:  # noqa: BLE001 - CommClosedError / OSError / TimeoutError while a worker restarts
            if attempt == DASK_RETRIES:
                raise
            time.sleep(0.5)
    raise AssertionError("unreachable")


def die_with_parent(parent: int | None) -> None:
    """Linux: this pool worker gets SIGKILL when the process that started it dies (even by SIGKILL).

    ``parent`` (forked workers: the pool's process) is checked too; a
    forkserver's worker is its server's child, which dies with the pool's.
    """
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)   # PR_SET_PDEATHSIG
    if parent is not None and os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)


def _install(shared: Any, parent: int | None) -> None:
    global _SHARED
    die_with_parent(parent)
    _SHARED = shared


def _run_installed(fn: Callable[[Any, Any], Any], task: Any) -> Any:
    return fn(task, _SHARED)


@contextlib.contextmanager
def shut_down_on_error(executor: Executor) -> Iterator[None]:
    """``with executor`` that, on an error, cancels what is left instead of waiting for it."""
    try:
        yield
    except BaseException:
        if isinstance(executor, ProcessPoolExecutor):
            executor.shutdown(wait=False, cancel_futures=True)
            for child in multiprocessing.active_children():
                child.kill()
        else:
            executor.shutdown(wait=False)
        raise
    executor.shutdown(wait=True)


@contextlib.contextmanager
def pool_dies_on_sigterm() -> Iterator[None]:
    """SIGTERM ends the pool's workers before this process dies of it (main thread only; else nothing)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, _frame):
        for child in multiprocessing.active_children():
            child.kill()
        signal.signal(signum, previous if callable(previous) else signal.SIG_DFL)
        os.kill(os.getpid(), signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_tasks(fn: Callable[[Any, Any], Any], tasks: Sequence[Any] | Callable[[int], Sequence[Any]],
              shared: Any = None, *, workers: int | None = 1, scheduler: str | None = None, progress: bool = False,
              desc: str = "tasks", unit: str = "task", what: str = "the output", start_method: str | None = None,
              weight: Callable[[Any], int] | None = None,
              then: Callable[[int, Any], tuple[Callable[[Any, Any], Any], Any] | None] | None = None,
              here: bool = False, first_here: Callable[[], Any] | None = None) -> list[Any]:
    """``[fn(task, shared) for task in tasks]``, run by ``workers`` local processes or the Dask ``scheduler``.

    ``fn`` must be a module-level function (it is pickled by name). One
    worker (or one task) runs in this process. ``tasks`` may be a function
    of the worker count (1 in this process, the pool's size, or the Dask
    cluster's threads) that plans them. ``weight(task)`` is how many of the
    progress bar's units a task counts (default 1). ``start_method`` picks
    the pool's multiprocessing context (None: the platform's default).
    Failures are one-line :class:`UsdInteractError` s; ``what`` names what
    is left untouched ("the scene").

    ``then(i, result)`` (called here, as each result arrives) may return a
    follow-up ``(fn2, task2)``: it runs on the same workers, ``fn2(task2,
    shared)``, after the tasks already queued, and task ``i``'s result is
    then the pair ``(result, fn2's result)``. A tiled scene's write so starts
    on a worker that the compose's last tiles leave idle.

    ``here`` (a local pool, no ``then``; not used with a ``scheduler``):
    this process is one of the ``workers``, beside a pool of one fewer. It
    runs tasks on a thread from the start, while the pool's workers start (a
    second or two of a short run), each task going to whichever is free
    first; ``first_here()`` (only with ``here``, no ``scheduler``) runs on
    that thread before it takes any (in one process: before the tasks). A
    failure waits for this process's task at hand before it is raised.
    """
    n_workers = check_workers(workers)
    plan = tasks if callable(tasks) else (lambda _n, given=list(tasks): given)

    def step(t: Any) -> int:
        return weight(t) if weight else 1

    def bar_for(planned: list) -> tqdm:
        return tqdm(total=sum(step(t) for t in planned), desc=desc, unit=unit, disable=not progress)

    def grow(bar: tqdm, t: Any) -> None:   # a follow-up counts as much as its task
        bar.total += step(t)
        bar.refresh()

    if here and then is not None:
        raise ValueError("run_tasks: here= takes no then= follow-ups")
    if first_here is not None and (not here or scheduler is not None):
        raise ValueError("run_tasks: first_here= needs here= and a local pool")
    if scheduler is None:
        tasks = list(plan(n_workers))
        if n_workers <= 1 or len(tasks) <= 1:
            if first_here is not None:
                first_here()
            with bar_for(tasks) as bar:
                out = []
                for i, t in enumerate(tasks):
                    out.append(fn(t, shared))
                    bar.update(step(t))
                    follow = then(i, out[-1]) if then else None
                    if follow is not None:
                        grow(bar, t)
                        out[-1] = (out[-1], follow[0](follow[1], shared))
                        bar.update(step(t))
            return out
        if here:
            return _run_here_and_pooled(fn, tasks, shared, n_workers, partial(bar_for, tasks), step, what, desc,
                                        start_method, first_here)

    results: dict[int, Any] = {}
    firsts: dict[int, Any] = {}   # a task's own result while its follow-up runs
    follow_ups: dict[int, tuple] = {}
    client = None
    try:
        executor: Executor
        if scheduler is not None:
            client = dask_client(scheduler)
            tasks = list(plan(max(1, sum(client.nthreads().values()))))
            remote = scatter_shared(client, shared)
            executor = client.get_executor()

            def submit(i: int, call: tuple | None = None):
                f, task = call if call is not None else (fn, tasks[i])
                return executor.submit(f, task, remote)
        else:
            ctx = multiprocessing.get_context(start_method)
            parent = os.getpid() if ctx.get_start_method() == "fork" else None
            executor = ProcessPoolExecutor(max_workers=min(n_workers, len(tasks)), mp_context=ctx,
                                           initializer=_install, initargs=(shared, parent))

            def submit(i: int, call: tuple | None = None):
                f, task = call if call is not None else (fn, tasks[i])
                return _submit_local(executor, i, desc, what, f, task)
        with shut_down_on_error(executor), pool_dies_on_sigterm():
            pending = {submit(i): (i, 0) for i in range(len(tasks))}
            # the bar (and its monitor thread) only after the pool has forked its workers
            with bar_for(tasks) as bar:
                idle_since = time.monotonic()
                while pending:
                    done, _ = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
                    for fut in done:
                        i, tries = pending.pop(fut)
                        try:
                            result = fut.result()
                        except BrokenProcessPool:
                            raise _died(i, desc, what) from None
                        except UsdInteractError:
                            raise
                        except Exception as err:  # noqa: BLE001 - a Dask worker lost with the task's data
                            if client is None:
                                raise
                            if tries >= DASK_RETRIES:
                                raise UsdInteractError(f"--scheduler {scheduler}: task {i} of {desc} failed "
                                                       f"{tries + 1} times ({type(err).__name__}: {one_line(err)}); {what} "
                                                       "is untouched") from None
                            remote = scatter_shared(client, shared)
                            pending[submit(i, follow_ups.get(i))] = (i, tries + 1)
                            continue
                        bar.update(step(tasks[i]))
                        if i in follow_ups:
                            results[i] = (firsts.pop(i), result)
                            continue
                        follow = then(i, result) if then else None
                        if follow is None:
                            results[i] = result
                            continue
                        grow(bar, tasks[i])
                        firsts[i], follow_ups[i] = result, follow
                        pending[submit(i, follow)] = (i, 0)
                    if client is not None:
                        if client.nthreads():
                            idle_since = time.monotonic()
                        elif time.monotonic() - idle_since > DASK_TIMEOUT:
                            raise UsdInteractError(f"--scheduler {scheduler}: the cluster lost every worker "
                                                   f"(none for {DASK_TIMEOUT:g} s); {what} is untouched")
    except UsdInteractError:
        raise
    except Exception as err:
        if client is None:
            raise
        raise UsdInteractError(f"--scheduler {scheduler}: the Dask run failed ({type(err).__name__}: "
                               f"{one_line(err)}); {what} is untouched") from None
    finally:
        if client is not None:
            client.close()
    return [results[i] for i in range(len(tasks))]


def _died(i: int, desc: str, what: str) -> UsdInteractError:
    return UsdInteractError(f"a worker process died (out of memory or killed) on task {i} of {desc}; {what} is "
                            "untouched; try fewer --workers")


def _submit_local(executor: ProcessPoolExecutor, i: int, desc: str, what: str, fn: Callable[[Any, Any], Any],
                  task: Any) -> Future:
    """Task ``i`` handed to a local pool; a worker that dies as it starts (the pipe its task goes down broken) is
    the same one-line error as one that dies running a task."""
    try:
        return executor.submit(_run_installed, fn, task)
    except (BrokenProcessPool, OSError):
        raise _died(i, desc, what) from None


def _run_here_and_pooled(fn: Callable[[Any, Any], Any], tasks: list[Any], shared: Any, n_workers: int,
                         new_bar: Callable[[], tqdm],
                         step: Callable[[Any], int], what: str, desc: str, start_method: str | None,
                         first_here: Callable[[], Any] | None) -> list[Any]:
    """:func:`run_tasks` with ``here``: this process's thread and a pool of ``n_workers - 1`` take the tasks in
    order, each the next one when it is free (the pool is handed one per worker at a time, so none waits in its
    queue while this process could run it)."""
    left = deque(range(len(tasks)))
    results: dict[int, Any] = {}
    stop = threading.Event()
    bar: tqdm | None = None

    def take() -> int | None:
        try:
            return None if stop.is_set() else left.popleft()   # popleft is atomic: the thread and this loop share it
        except IndexError:
            return None

    def run_here() -> None:
        if first_here is not None:
            first_here()
        while (i := take()) is not None:
            results[i] = fn(tasks[i], shared)
            if bar is not None:
                bar.update(step(tasks[i]))

    ctx = multiprocessing.get_context(start_method)
    parent = os.getpid() if ctx.get_start_method() == "fork" else None
    size = min(n_workers - 1, len(tasks) - 1)
    executor = ProcessPoolExecutor(max_workers=size, mp_context=ctx, initializer=_install, initargs=(shared, parent))
    mine = ThreadPoolExecutor(1, thread_name_prefix="usdinteract-here")
    local: Future | None = None
    try:
        with shut_down_on_error(executor), pool_dies_on_sigterm():
            # a pool that forks does so on its first task: this process's thread (and the bar's monitor) after it;
            # else the thread first, as a worker's start blocks the first submit until the workers' server is up
            if parent is None:
                bar = new_bar()
                local = mine.submit(run_here)
            pending: dict[Future, int] = {}
            for _ in range(size):
                if (i := take()) is not None:
                    pending[_submit_local(executor, i, desc, what, fn, tasks[i])] = i
            if local is None:
                bar = new_bar()
                local = mine.submit(run_here)
            while pending or local is not None:
                done, _ = wait([*pending, *([local] if local is not None else [])], timeout=1.0,
                               return_when=FIRST_COMPLETED)
                for fut in done:
                    if fut is local:
                        local.result()   # this process's error, raised as it is
                        local = None
                        continue
                    i = pending.pop(fut)
                    try:
                        results[i] = fut.result()
                    except BrokenProcessPool:
                        raise _died(i, desc, what) from None
                    bar.update(step(tasks[i]))
                    if (j := take()) is not None:
                        pending[_submit_local(executor, j, desc, what, fn, tasks[j])] = j
    except BaseException:
        stop.set()   # this process's thread takes no more, and its task at hand ends before the error is raised
        raise
    finally:
        mine.shutdown(wait=True)
        if bar is not None:
            bar.close()
    return [results[i] for i in range(len(tasks))]


__all__ = ["DASK_RETRIES", "DASK_TIMEOUT", "available_cpus", "check_workers", "dask_client", "die_with_parent",
           "one_line", "pool_dies_on_sigterm", "run_tasks", "scatter_shared", "shut_down_on_error"]
