"""Patterns files: named PatternLists with optional sampling ranges and weights (TOML).

Format::

    [defaults]                  # optional, applies to every pattern
    top_k = 3
    r = [0.6, 1.4, 5]           # metres: [min, max, count] or [value]; default: around the launch reach
    theta1 = [-0.35, 0.35, 5]   # radians, offsets around the launch bearing
    theta2 = [-0.35, 0.35, 5]
    delay = [-0.3, 0.3, 7]      # seconds, offsets around the timing the pattern implies
    weights = { contact = 1.0, distance = 1.0, orientation = 1.0, timing = 1.0 }

    [[pattern]]
    name = "jab_hit"
    sequence = [[1, "jab"], [2, "hit_head"]]     # or ["1:jab", "2:hit_head"]
    top_k = 2                                     # any default may be overridden here

    [[pattern]]
    name = "two_on_one"                           # characters 1..4: every one from 1 to the highest acts
    sequence = [[1, "jab"], [3, "hit_head"], [2, "straight"], [3, "hit_head"]]

The ranges place character 2 relative to character 1; in a pattern of three
or four characters every other character gets the same ranges around its own
launch centre (patches.search).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import AnnotationError

MAX_ENTRIES = 10
MAX_CHARACTERS = 4
WEIGHT_TERMS = ("contact", "distance", "orientation", "timing")
RANGE_KEYS = ("r", "theta1", "theta2", "delay")
DEFAULT_RANGES = {
    "r": (-0.3, 0.3, 7),
    "theta1": (-0.35, 0.35, 5),
    "theta2": (-0.35, 0.35, 5),
    "delay": (-0.3, 0.3, 13),
}


class PatternError(AnnotationError):
    """A patterns file that cannot be used; names the file, the pattern and the entry."""


@dataclass(frozen=True)
class Pattern:
    """One PatternList: ordered (character, label) entries fixing the starting order of actions.

    Ranges are (min, max, count) offsets around the centre the launch parameters
    give (``r`` may instead be absolute when ``r_absolute``).
    """

    name: str
    entries: tuple[tuple[int, str], ...]
    top_k: int = 3
    ranges: dict[str, tuple[float, float, int]] = field(default_factory=lambda: dict(DEFAULT_RANGES))
    r_absolute: bool = False
    weights: dict[str, float] = field(default_factory=lambda: dict.fromkeys(WEIGHT_TERMS, 1.0))
    source: str = ""
    line: int | None = None

    @property
    def characters(self) -> tuple[int, ...]:
        """The pattern's characters, 1..N."""
        return tuple(range(1, max(c for c, _ in self.entries) + 1))

    def labels_of(self, char: int) -> list[str]:
        return [label for c, label in self.entries if c == char]

    def as_strings(self) -> list[str]:
        return [f"{c}:{label}" for c, label in self.entries]


def _key_line(text: str, key: str) -> int | None:
    """Line of the first ``key = ...`` assignment, if any."""
    m = re.search(rf"^\s*{re.escape(key)}\s*=", text, re.M)
    return text.count("\n", 0, m.start()) + 1 if m else None


def _pattern_lines(text: str) -> list[int]:
    return [i + 1 for i, ln in enumerate(text.splitlines()) if re.match(r"\s*\[\[\s*pattern\s*\]\]", ln)]


_ENTRY_RE = re.compile(r"\[\s*-?\d+\s*,\s*\"[^\"]*\"\s*\]|\"\s*-?\d+\s*:[^\"]*\"|\{[^}]*\}|\"[^\"]*\"|-?\d+")


def _entry_line(text: str, start: int, n: int) -> int:
    """Line of the n-th entry of the 'sequence' of the pattern whose table starts at line ``start``."""
    lines = text.splitlines(keepends=True)
    offset = sum(len(ln) for ln in lines[: start - 1])
    m = re.compile(r"^\s*sequence\s*=\s*\[", re.M).search(text, offset)
    nxt = re.compile(r"^\s*\[", re.M).search(text, offset + 1 + len(lines[start - 1]) if start - 1 < len(lines) else offset)
    if not m or (nxt and nxt.start() < m.start()):
        return start
    for k, e in enumerate(_ENTRY_RE.finditer(text, m.end())):
        if k == n:
            return text.count("\n", 0, e.start()) + 1
    return text.count("\n", 0, m.start()) + 1


MAX_RANGE_COUNT = 10_000
"""Samples per range (the search's memory for the whole grid is checked before it runs, patches.generate)."""


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _range(value, key: str, err) -> tuple[float, float, int]:
    if _number(value):
        return (float(value), float(value), 1)
    if isinstance(value, list) and len(value) == 1 and _number(value[0]):
        return (float(value[0]), float(value[0]), 1)
    if (
        isinstance(value, list) and len(value) == 3
        and all(_number(v) for v in value)
        and float(value[2]).is_integer() and value[2] >= 1 and value[0] <= value[1]
    ):
        if value[2] > MAX_RANGE_COUNT:
            raise err(f"'{key}' asks for {int(value[2])} samples; at most {MAX_RANGE_COUNT} per range")
        return (float(value[0]), float(value[1]), int(value[2]))
    raise err(f"'{key}' must be a finite number or [min, max, count] with min <= max and count >= 1, got {value!r}")


def _settings(table: dict, base: dict, err) -> dict:
    out = {"top_k": base["top_k"], "ranges": dict(base["ranges"]), "weights": dict(base["weights"]),
           "r_absolute": base["r_absolute"]}
    if "top_k" in table:
        k = table["top_k"]
        if not isinstance(k, int) or isinstance(k, bool) or k < 1:
            raise err(f"'top_k' must be a positive integer, got {k!r}")
        out["top_k"] = k
    for key in RANGE_KEYS:
        if key in table:
            out["ranges"][key] = _range(table[key], key, err)
            if key == "r":
                out["r_absolute"] = bool(table.get("r_absolute", True))
    if "weights" in table:
        w = table["weights"]
        if not isinstance(w, dict):
            raise err("'weights' must be a table")
        for k, v in w.items():
            if k not in WEIGHT_TERMS:
                raise err(f"unknown weight {k!r}; terms: {', '.join(WEIGHT_TERMS)}")
            if not _number(v) or v < 0:
                raise err(f"weight {k!r} must be a finite non-negative number, got {v!r}")
            out["weights"][k] = float(v)
    return out


def read_patterns(path: str | Path, labels: set[str] | None = None) -> list[Pattern]:
    """Parse and validate a patterns file; ``labels`` are the library's unit labels."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise PatternError(f"cannot read patterns file: {e.strerror}", where=path) from None
    try:
        text = raw.decode("utf-8")
        data = tomllib.loads(text)
    except UnicodeDecodeError:
        raise PatternError("not a UTF-8 text file", where=path, line=1) from None
    except tomllib.TOMLDecodeError as e:
        line = getattr(e, "lineno", None)
        msg = getattr(e, "msg", str(e))
        raise PatternError(f"invalid TOML: {msg}", where=path, line=line) from None

    starts = _pattern_lines(text)
    unknown = set(data) - {"defaults", "pattern"}
    if unknown:
        raise PatternError(f"unknown top-level key(s) {', '.join(sorted(unknown))}; expected [defaults] and [[pattern]]", where=path)

    def file_err(msg: str, line: int | None = None) -> PatternError:
        return PatternError(msg, where=path, line=line)

    base = {"top_k": 3, "ranges": dict(DEFAULT_RANGES), "weights": dict.fromkeys(WEIGHT_TERMS, 1.0), "r_absolute": False}
    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict):
        raise file_err("[defaults] must be a table")
    base = _settings(defaults, base, lambda m: file_err(f"[defaults]: {m}"))

    tables = data.get("pattern", [])
    if not isinstance(tables, list) or not tables:
        raise file_err("no patterns: add at least one [[pattern]] table with a 'sequence'")
    if not all(isinstance(t, dict) for t in tables):
        raise file_err("'pattern' must be an array of tables ([[pattern]]), not a value",
                       starts[0] if starts else _key_line(text, "pattern"))
    patterns: list[Pattern] = []
    seen: set[str] = set()
    for i, table in enumerate(tables):
        line = starts[i] if i < len(starts) else None
        name = table.get("name", f"pattern_{i}")

        def err(msg: str, n: int | None = None, _line=line, _name=name) -> PatternError:
            at = _entry_line(text, _line, n) if (n is not None and _line) else _line
            return PatternError(f"pattern {_name!r}: {msg}", where=path, line=at)

        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
            raise err("'name' must be an identifier (letters, digits, underscore)")
        if name in seen:
            raise err("duplicate pattern name")
        seen.add(name)
        seq = table.get("sequence")
        if not isinstance(seq, list) or not seq:
            raise err("'sequence' must be a non-empty list of [character, action] entries")
        if len(seq) >= MAX_ENTRIES:
            raise err(f"{len(seq)} entries; a PatternList has fewer than {MAX_ENTRIES}", n=MAX_ENTRIES - 1)
        entries: list[tuple[int, str]] = []
        for n, e in enumerate(seq):
            if isinstance(e, str) and re.fullmatch(r"\s*\d+\s*:\s*\S+\s*", e):
                c_str, label = e.split(":", 1)
                char, label = int(c_str), label.strip()
            elif isinstance(e, list) and len(e) == 2 and isinstance(e[0], int) and isinstance(e[1], str):
                char, label = e
            else:
                raise err(f"entry {n + 1} {e!r} must be [character, \"action\"] or \"character:action\"", n=n)
            if not 1 <= char <= MAX_CHARACTERS:
                raise err(f"entry {n + 1}: character must be 1 to {MAX_CHARACTERS}, got {char}", n=n)
            if labels is not None and label not in labels:
                raise err(f"entry {n + 1}: unknown action {label!r}; the library has: {', '.join(sorted(labels))}", n=n)
            entries.append((char, label))
        chars = {c for c, _ in entries}
        if len(chars) == 1:
            raise err(f"only character {chars.pop()} acts; a pattern needs characters 1 and 2 at least")
        missing = sorted(set(range(1, max(chars) + 1)) - chars)
        if missing:
            n = next(k for k, (c, _) in enumerate(entries) if c > missing[0])
            raise err(f"entry {n + 1}: character {entries[n][0]} but character {missing[0]} has no entry; "
                      f"the characters of a pattern are 1 to {max(chars)}, each with an entry", n=n)
        extra = set(table) - {"name", "sequence", "top_k", "weights", "r_absolute", *RANGE_KEYS}
        if extra:
            raise err(f"unknown key(s) {', '.join(sorted(extra))}")
        s = _settings(table, base, err)
        patterns.append(Pattern(name=name, entries=tuple(entries), top_k=s["top_k"], ranges=s["ranges"],
                                r_absolute=s["r_absolute"], weights=s["weights"], source=str(path), line=line))
    return patterns


def read_pattern_files(paths, labels: set[str] | None = None) -> list[Pattern]:
    """Patterns of one file or several, in order; a name given twice is an error naming its second place."""
    paths = [paths] if isinstance(paths, (str, Path)) else list(paths)
    out: list[Pattern] = []
    seen: dict[str, Pattern] = {}
    for path in paths:
        for p in read_patterns(path, labels):
            if p.name in seen:
                first = seen[p.name]
                raise PatternError(f"pattern {p.name!r}: duplicate pattern name (first in {first.source}"
                                   f"{f':{first.line}' if first.line else ''})", where=path, line=p.line)
            seen[p.name] = p
            out.append(p)
    return out
