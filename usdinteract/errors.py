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
