"""Command line: thin verbs over usdinteract.api."""

from __future__ import annotations

import json
import sys
from functools import wraps
from pathlib import Path

import click

from . import api
from .errors import UsdInteractError


def _user_errors(fn):
    """Print input errors as one line on stderr and exit 1, without a traceback."""

    @wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except UsdInteractError as err:
            click.echo(f"usdinteract: error: {err}", err=True)
            sys.exit(1)
        except (FileNotFoundError, IsADirectoryError, PermissionError) as err:
            click.echo(f"usdinteract: error: {err.filename}: {err.strerror}", err=True)
            sys.exit(1)

    return wrapper


def _units_option(value: str) -> str | float:
    try:
        return float(value)
    except ValueError:
        return value


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="usdinteract")
def main() -> None:
    """usdinteract: dense multi-character interaction scenes from single-character mocap, as USD."""


@main.group()
def library() -> None:
    """Motion libraries: action units on an action-level motion graph."""


@library.command("build")
@click.option("--bvh", "bvh", multiple=True, type=click.Path(dir_okay=False, path_type=Path),
              help="BVH clip (repeatable). With --annotations, overrides the file paths it names.")
@click.option("--annotations", type=click.Path(dir_okay=False, path_type=Path),
              help="TOML annotation file: frame ranges and labels per clip.")
@click.option("--auto", is_flag=True, help="Cut the BVH clips into units with the automatic segmenter.")
@click.option("--write-annotations", type=click.Path(dir_okay=False, path_type=Path),
              help="With --auto: write the proposed units as an annotation file to correct.")
@click.option("--builtin", is_flag=True, help="The built-in keyframed fighter (needs no data).")
@click.option("--fps", type=float, default=30.0, show_default=True, help="Library frame rate.")
@click.option("--units", default="auto", show_default=True,
              help="BVH length unit: auto, m, cm, mm, in, cmu, or metres per unit.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Library root layer (LIB.usda).")
@_user_errors
def library_build(bvh, annotations, auto, write_annotations, builtin, fps, units, output) -> None:
    """Build a library stage from BVH files or the built-in fighter."""
    lib = api.build_library(
        output, bvh=bvh, annotations=annotations, auto=auto, builtin=builtin, fps=fps,
        units=_units_option(units), write_annotations=write_annotations,
    )
    click.echo(f"wrote {output}: {len(lib.clips)} clips, {len(lib.units)} units, {len(lib.poses)} standard poses")


def _print_library_info(data: dict) -> None:
    click.echo(f"library {data['name']}  ({data['fps']:g} fps)")
    click.echo(f"clips: {len(data['clips'])}, frames: {data['frames']}")
    for c in data["clips"]:
        click.echo(f"  {c['name']:<40} {c['frames']:>6} frames  {c['joints']} joints")
    click.echo(f"units: {data['units']}")
    for label, n in data["units_by_label"].items():
        click.echo(f"  {label:<16} {n}")
    click.echo(f"standard poses: {len(data['standard_poses'])}")
    for p in data["standard_poses"]:
        click.echo(f"  {p['name']:<16} {p['boundary_frames']} boundary frames")
    g = data["graph"]
    click.echo(f"graph: {g['nodes']} nodes, {len(g['edges'])} edges, "
               f"{len(g['strongly_connected_components'])} strongly connected components")
    for e in g["edges"]:
        click.echo(f"  {e['from']} -> {e['to']}  {e['label']}  ({e['unit']})")


@main.command("info")
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
@_user_errors
def info_cmd(file: Path, as_json: bool) -> None:
    """What a library stage holds: clips, frames, units by label, standard poses, graph edges."""
    data = api.info(file)
    if as_json:
        click.echo(json.dumps(data, indent=2))
    else:
        _print_library_info(data)


@main.command("check")
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@_user_errors
def check_cmd(file: Path) -> None:
    """Validate a stage: USD's validators plus the project's invariants. Exit 1 on errors."""
    from .usd.validate import format_issues

    issues = api.check(file)
    errors = [i for i in issues if i.is_error]
    if issues:
        click.echo(format_issues(issues))
    click.echo(f"{file}: {len(errors)} errors, {len(issues) - len(errors)} warnings")
    if errors:
        sys.exit(1)


if __name__ == "__main__":
    main()
