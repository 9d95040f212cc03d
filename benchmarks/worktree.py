"""A git worktree of another revision, for a benchmark's ``--before REV`` (measured the same way, in one run)."""

from __future__ import annotations

import contextlib
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def git_worktree(rev: str, prefix: str) -> Iterator[Path]:
    """A detached checkout of ``rev`` under the system temp folder, removed afterwards."""
    with tempfile.TemporaryDirectory(prefix=prefix) as d:
        tree = Path(d) / "tree"
        subprocess.run(["git", "worktree", "add", "--detach", str(tree), rev], cwd=ROOT, check=True,
                       capture_output=True)
        try:
            yield tree
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, capture_output=True)
