"""Tiles on a loopback Dask LocalCluster: the same bytes as one local process; a worker killed while a tile runs
ends in a complete scene or a clear one-line error, never a partial scene."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest
import test_tiles
from test_tiles import TILED, layer_bytes

from usdinteract import api
from usdinteract.errors import UsdInteractError

distributed = pytest.importorskip("distributed")
tiled = test_tiles.tiled    # the session fixture: TILED composed once for both modules


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  host="127.0.0.1") as c:
        yield c


@pytest.fixture(scope="module")
def one_process(request):
    """The bytes of TILED composed and written by one process (at tmp/<dir>/w1/SCENE.usda)."""
    return layer_bytes(request.getfixturevalue("tiled")[0])


def test_dask_writes_the_same_bytes_as_one_process(cluster, one_process, tmp_path, builtin_connected):
    root = tmp_path / "w" / "SCENE.usda"    # as deep as one_process's: the same relative path to the library
    api.compose(builtin_connected, root, scheduler=cluster.scheduler_address, progress=False, **TILED)
    assert layer_bytes(root) == one_process
    assert "SCENE_anim_t01.usdc" in one_process


def _kill_a_busy_worker(address: str, killed: list, stop: threading.Event) -> None:
    """Kill (SIGKILL) the process of the first worker seen running a task."""
    with distributed.Client(address, set_as_default=False) as client:
        while not stop.is_set():
            busy = [w for w, tasks in client.processing().items() if tasks]
            if busy:
                pids = client.run(os.getpid, workers=busy[:1])
                for pid in pids.values():
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                return
            time.sleep(0.02)


def test_a_worker_lost_mid_run_completes_or_fails_cleanly(cluster, one_process, tmp_path, builtin_connected):
    root = tmp_path / "w" / "SCENE.usda"    # as deep as one_process's: the same relative path to the library
    killed: list[int] = []
    stop = threading.Event()
    killer = threading.Thread(target=_kill_a_busy_worker, args=(cluster.scheduler_address, killed, stop))
    killer.start()
    try:
        api.compose(builtin_connected, root, scheduler=cluster.scheduler_address, progress=False, **TILED)
    except UsdInteractError as err:
        message = str(err)
        assert "\n" not in message and "--scheduler" in message and "untouched" in message, message
        assert not root.parent.exists() or not list(root.parent.glob("SCENE*")), "a partial scene"
    else:
        assert layer_bytes(root) == one_process    # the lost tile ran again, elsewhere: the same scene
    finally:
        stop.set()
        killer.join()
    assert killed, "no worker was seen running a tile"
