"""Safe output: never over an input, and a set of files replaced as a whole or not at all.

:func:`atomic_dir_outputs` writes every file of a set into a temporary folder
beside the targets (``.usdinteract-<pid>-*``), then commits them through a
journal: once the ``COMMIT`` marker exists the new set is authoritative, and
a run killed while renaming the files into place is completed ("rolled
forward") by the next reader or writer of that folder
(:func:`recover_folder`). A kill before the marker leaves the old set. The
temporary folders of dead runs are removed the same way.

:func:`refuse_overwrite` is the other half: an output that is (or is a link
to) any input file is refused before work starts.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import UsdInteractError

TEMP_PREFIX = ".usdinteract-"
_MARKER = "COMMIT"
_NEW = "new"
_ACTIVE: contextvars.ContextVar[tuple[Path, Path, dict[Path, Path]] | None] = contextvars.ContextVar(
    "usdinteract_atomic_write", default=None)


def _same_file(a: Path, b: Path) -> bool:
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def refuse_overwrite(inputs: Iterable[str | Path], outputs: Iterable[str | Path], option: str = "-o") -> None:
    """A one-line error when an output path is, or would overwrite, one of ``inputs`` (real paths compared)."""
    ins = [Path(p) for p in inputs if p is not None]
    for out in outputs:
        out = Path(out)
        for inp in ins:
            if _same_file(out, inp):
                raise UsdInteractError(f"{option} {out} would overwrite the input {inp}; choose another output",
                                       where=out)


def stage_files(path: str | Path) -> list[Path]:
    """The files a USD stage reads: its root layer and every sublayer, reference and payload, recursively."""
    from pxr import Sdf

    out: list[Path] = []
    todo = [str(Path(path).resolve())]
    seen: set[str] = set()
    while todo:
        ident = todo.pop()
        if ident in seen:
            continue
        seen.add(ident)
        out.append(Path(ident))
        try:
            layer = Sdf.Layer.FindOrOpen(ident)
        except Exception:  # an unreadable layer has no dependencies to follow  # noqa: BLE001
            layer = None
        if layer is None:
            continue
        for dep in layer.GetCompositionAssetDependencies():
            if not dep:
                continue
            todo.append(os.path.normpath(os.path.join(os.path.dirname(ident), dep)))
    return out


def _pid_of(folder: Path) -> int | None:
    parts = folder.name[len(TEMP_PREFIX):].split("-", 1)
    return int(parts[0]) if parts and parts[0].isdigit() else None


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _roll_forward(tmpdir: Path, targets_dir: Path) -> None:
    """Rename what is left of a committed set into place (idempotent: renamed files are gone from new/)."""
    new = tmpdir / _NEW
    if new.is_dir():
        for f in sorted(new.iterdir()):
            os.replace(f, targets_dir / f.name)


def recover_folder(folder: str | Path) -> None:
    """Finish or discard the writes of dead runs in ``folder``: committed sets are completed, others removed."""
    folder = Path(folder)
    try:
        entries = [p for p in folder.iterdir() if p.name.startswith(TEMP_PREFIX) and p.is_dir()]
    except OSError:
        return
    for tmpdir in entries:
        pid = _pid_of(tmpdir)
        if pid is not None and _alive(pid):
            continue
        try:
            if (tmpdir / _MARKER).exists():
                _roll_forward(tmpdir, folder)
        except OSError:
            continue  # read-only folder: leave it for a run that may write
        shutil.rmtree(tmpdir, ignore_errors=True)


def _test_kill_hook(step: int) -> None:
    """Tests kill the process at commit step ``step`` (USDINTERACT_TEST_KILL_AT) to prove the journal."""
    at = os.environ.get("USDINTERACT_TEST_KILL_AT")
    if at is not None and int(at) == step:
        os._exit(137)


@contextlib.contextmanager
def atomic_dir_outputs(targets: list[Path]) -> Iterator[dict[Path, Path]]:
    """Yield a mapping target -> temporary path; on success the whole set replaces the targets.

    Every target must be in the same folder. On an exception before the
    commit no target is touched; a kill at any moment leaves, once the next
    run has recovered the folder, either the whole old set or the whole new one.
    """
    targets = [Path(t) for t in targets]
    folder = targets[0].parent
    if any(t.parent.resolve() != folder.resolve() for t in targets):
        raise ValueError("atomic_dir_outputs: every target must be in one folder")
    outer = _ACTIVE.get()
    if outer is not None and outer[0] == folder.resolve():
        # nested in a write to the same folder: join it, so both sets commit as one
        mapping = {t: outer[1] / t.name for t in targets}
        outer[2].update(mapping)
        yield mapping
        return
    recover_folder(folder)
    tmpdir = Path(tempfile.mkdtemp(prefix=f"{TEMP_PREFIX}{os.getpid()}-", dir=folder))
    new = tmpdir / _NEW
    new.mkdir()
    mapping = {t: new / t.name for t in targets}
    committed = False
    token = _ACTIVE.set((folder.resolve(), new, mapping))
    try:
        try:
            yield mapping
        finally:
            _ACTIVE.reset(token)
        _test_kill_hook(0)
        marker = tmpdir / f".{_MARKER}"
        marker.touch()
        os.replace(marker, tmpdir / _MARKER)  # the switch: from here on the new set is the truth
        committed = True
        for k, (target, tmp) in enumerate(mapping.items(), start=1):
            if tmp.exists():
                os.replace(tmp, target)
            _test_kill_hook(k)
    except BaseException:
        if committed:  # finish what the journal promised; if even that fails, the next run will
            with contextlib.suppress(OSError):
                _roll_forward(tmpdir, folder)
        raise
    finally:
        if not committed or not (new.is_dir() and any(new.iterdir())):
            shutil.rmtree(tmpdir, ignore_errors=True)
