"""``demo``: the main job on the built-in library, end to end (library, patches, connectivity, scene, previews)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..errors import UsdInteractError
from .inspection import check, format_issues, info
from .library import build_library
from .outputs import preview
from .patches import build_patches, connect
from .scene import compose


def _examples_dir() -> Path:
    """The example inputs (``builtin/patterns.toml``): installed, the ``usdinteract.examples`` package data
    (mapped from the top-level ``examples/``); in a source tree, ``examples/`` itself."""
    try:
        from .. import examples  # type: ignore[attr-defined]

        return Path(examples.__file__).parent
    except ImportError:
        return Path(__file__).resolve().parents[2] / "examples"


EXAMPLES = _examples_dir()


def demo(output: str | Path = "demo_out", *, characters: int = 50, seconds: float = 20.0, seed: int = 0,
         echo=print) -> dict[str, Any]:
    """The whole pipeline on the built-in library, writing stages and previews under ``output``.

    library build -> info -> check -> patches build (examples/builtin/patterns.toml and
    group_patterns.toml) -> connect ->
    compose (``characters`` x ``seconds``) -> check -> preview (library sheets, scene GIF and sheet).
    """
    import json

    def _check(path: Path) -> None:
        echo(f"== check {path}")
        issues = check(path)
        errors = [i for i in issues if i.is_error]
        if issues:
            echo(format_issues(issues))
        echo(f"{len(errors)} errors")
        if errors:
            raise UsdInteractError(f"the demo stage failed validation with {len(errors)} errors", where=path)

    out = Path(output)
    out.mkdir(parents=True, exist_ok=True)
    lib_path = out / "library" / "LIB.usda"
    echo(f"== library build --builtin -o {lib_path}")
    build_library(lib_path, builtin=True)
    data = info(lib_path)
    (out / "library_info.json").write_text(json.dumps(data, indent=2))
    echo(f"{data['units']} units, {len(data['standard_poses'])} standard poses, "
         f"{len(data['graph']['edges'])} graph edges; labels: {', '.join(data['units_by_label'])}")
    summary: dict[str, Any] = {"library": str(lib_path), "info": data}
    _check(lib_path)

    # two-character patterns and those of three and four (two on one, two against two)
    patterns = [EXAMPLES / "builtin" / "patterns.toml", EXAMPLES / "builtin" / "group_patterns.toml"]
    echo(f"== patches build {lib_path} " + " ".join(f"--patterns {p}" for p in patterns))
    found = build_patches(lib_path, patterns)
    by_chars = {k: sum(p.characters == k for p in found) for k in sorted({p.characters for p in found})}
    echo(f"{len(found)} patches from {len({p.pattern for p in found})} patterns; by characters: "
         + ", ".join(f"{n} of {k}" for k, n in by_chars.items()))

    echo(f"== connect {lib_path}")
    con = connect(lib_path)
    echo(f"{con['entries']} entries ({', '.join(f'{k} {n}' for k, n in con['by_kind'].items())}); "
         f"{len(con['dead_ends'])} dead ends; largest strongly connected component {con['largest_scc_size']}"
         f" of {con['patches']}")
    _check(lib_path)

    scene_path = out / "scene" / "SCENE.usda"
    echo(f"== compose {lib_path} -o {scene_path} --characters {characters} --seconds {seconds:g} --seed {seed}")
    res = compose(lib_path, scene_path, characters=characters, seconds=seconds, seed=seed)
    sdata = info(scene_path)
    (out / "scene_info.json").write_text(json.dumps(sdata, indent=2))
    echo(f"{sdata['characters']} characters, {sdata['events']} events, "
         f"{100 * sdata['interaction_share']:.1f} % of character-time in interactions; "
         f"{res.report.size_summary()}")
    summary["scene"] = str(scene_path)
    _check(scene_path)

    echo(f"== preview {lib_path} --library-sheets")
    sheets = preview(lib_path, out / "preview" / "library", library_sheets=True)
    echo(f"== preview {scene_path} --gif --sheet --size 640x360")
    shots = preview(scene_path, out / "preview" / "scene", size=(640, 360), gif=True, sheet=True)
    written = [*sheets, *[p for p in shots if p.suffix in (".gif",) or "sheet" in p.name]]
    for p in written:
        echo(f"wrote {p}")
    summary["previews"] = [str(p) for p in written]
    return summary
