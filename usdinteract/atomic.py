"""Atomic output: write beside the target, then rename, so no half-written file is left."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_dir_outputs(targets: list[Path]) -> Iterator[dict[Path, Path]]:
    """Yield a mapping target -> temporary path in the target's folder.

    On success every temporary file is renamed over its target (all or
    nothing as far as the file system allows); on any exception all
    temporaries are removed and no target is touched.
    """
    tmpdir = Path(tempfile.mkdtemp(prefix=".usdinteract-", dir=targets[0].parent))
    mapping = {t: tmpdir / t.name for t in targets}
    try:
        yield mapping
        for target, tmp in mapping.items():
            if tmp.exists():
                os.replace(tmp, target)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
