"""Errors the user can act on: each names the file and the place in it."""

from __future__ import annotations

from pathlib import Path


class UsdInteractError(Exception):
    """An error caused by bad input, reported to the user on one line.

    ``where`` is the file, ``line`` a 1-based line number and ``prim`` a prim
    path; the CLI prints ``str(err)`` without a traceback.
    """

    def __init__(
        self,
        message: str,
        where: str | Path | None = None,
        line: int | None = None,
        prim: str | None = None,
    ) -> None:
        self.message = message
        self.where = str(where) if where is not None else None
        self.line = line
        self.prim = prim
        super().__init__(self.__str__())

    def __str__(self) -> str:
        loc = self.where or ""
        if self.line is not None:
            loc += f":{self.line}"
        if self.prim:
            loc += f" <{self.prim}>" if loc else f"<{self.prim}>"
        return f"{loc}: {self.message}" if loc else self.message


class BvhError(UsdInteractError):
    """Malformed or unsupported BVH input."""


class AnnotationError(UsdInteractError):
    """Malformed annotation or patterns file."""


class SchemaError(UsdInteractError):
    """A stage that lacks the usdinteract schema or breaks its invariants."""


def memory_budget() -> int:
    """Bytes one step may allocate: half the memory available now (``USDINTERACT_MEMORY_LIMIT`` overrides)."""
    import os

    env = os.environ.get("USDINTERACT_MEMORY_LIMIT")
    if env:
        return int(float(env))
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024 // 2
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // 2
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def require_memory(nbytes: float, what: str, where: str | Path | None = None, line: int | None = None) -> None:
    """Raise a one-line error before work whose estimated memory ``nbytes`` exceeds :func:`memory_budget`."""
    limit = memory_budget()
    if nbytes > limit:
        raise UsdInteractError(f"{what} needs about {nbytes / 2**30:.1f} GB of memory; the limit is "
                               f"{limit / 2**30:.1f} GB (half the memory available)", where=where, line=line)
