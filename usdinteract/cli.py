"""Command line: thin verbs over usdinteract.api."""

from __future__ import annotations

import json
import sys
import warnings
from functools import wraps
from pathlib import Path

import click

from . import api
from .errors import UsdInteractError

_show_warning = warnings.showwarning


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """The project's warnings (they name file and line themselves) as one line; others as Python shows them."""
    if category.__module__.startswith("usdinteract."):
        click.echo(f"usdinteract: warning: {message}", err=True)
    else:
        _show_warning(message, category, filename, lineno, file, line)


def _user_errors(fn):
    """Print input errors as one line on stderr and exit 1, without a traceback; warnings as one line."""

    @wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            with warnings.catch_warnings():
                warnings.showwarning = _one_line_warning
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


class _BvhArguments(click.Command):
    """``library build``: every bare argument is a BVH file, so several files after one ``--bvh`` (``--bvh
    a.bvh b.bvh``, as the README shows) and positional files (``library build a.bvh b.bvh ...``) both read as
    ``--bvh a.bvh --bvh b.bvh``, in the order given."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        takes_value = {o for p in self.params if isinstance(p, click.Option) and not p.is_flag
                       for o in (*p.opts, *p.secondary_opts)}
        out: list[str] = []
        i = 0
        while i < len(args):
            a = args[i]
            if a == "--":  # everything after it is a file, even a name starting with "-"
                out += [x for f in args[i + 1:] for x in ("--bvh", f)]
                break
            if a.startswith("-") and a != "-":
                out.append(a)
                if a in takes_value and i + 1 < len(args):  # "-o LIB.usda": the next word is its value
                    out.append(args[i + 1])
                    i += 1
            else:
                out += ["--bvh", a]
            i += 1
        return super().parse_args(ctx, out)


@library.command("build", cls=_BvhArguments, options_metavar="[OPTIONS] [BVH]...")
@click.option("--bvh", "bvh", multiple=True, type=click.Path(dir_okay=False, path_type=Path),
              help="BVH clips: several after one --bvh, or as arguments. With --annotations they select the "
                   "annotated clips to use, and an annotated file not found where the annotation file says is "
                   "looked up among them by file name.")
@click.option("--annotations", type=click.Path(dir_okay=False, path_type=Path),
              help="TOML annotation file: frame ranges and labels per clip.")
@click.option("--auto", is_flag=True, help="Cut the BVH clips into units with the automatic segmenter.")
@click.option("--write-annotations", type=click.Path(dir_okay=False, path_type=Path),
              help="With --auto: write the proposed units as an annotation file to correct.")
@click.option("--builtin", is_flag=True, help="The built-in keyframed fighter (needs no data).")
@click.option("--fps", type=float, default=None,
              help="Library frame rate (default: the annotation file's [library] fps, else 30).")
@click.option("--units", default="auto", show_default=True,
              help="BVH length unit: auto, m, cm, mm, in, cmu, or metres per unit.")
@click.option("--roles", "roles", type=click.Path(dir_okay=False, path_type=Path),
              help="TOML role map (role = \"joint name\") overriding the inferred joint roles.")
@click.option("--no-complete", "no_complete", is_flag=True,
              help="Do not synthesise transitions and in-place steps where the action graph has holes.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Library root layer (LIB.usda).")
@_user_errors
def library_build(bvh, annotations, auto, write_annotations, builtin, fps, units, roles, no_complete,
                  output) -> None:
    """Build a library stage from BVH files or the built-in fighter."""
    lib = api.build_library(
        output, bvh=bvh, annotations=annotations, auto=auto, builtin=builtin, fps=fps,
        units=_units_option(units), write_annotations=write_annotations, roles=roles, complete=not no_complete,
    )
    syn = len(lib.synthesized)
    click.echo(f"wrote {output}: {len(lib.clips) - syn} clips, {len(lib.units) - syn} units, "
               f"{len(lib.poses)} standard poses")
    if syn:
        click.echo(f"synthesised {syn} units where the action graph had holes "
                   "(usdinteract:synthesized; --no-complete to leave them out)")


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
    if data.get("synthesized"):
        click.echo(f"synthesised units: {len(data['synthesized'])} (usdinteract:synthesized)")
        for s in data["synthesized"]:
            click.echo(f"  {s['unit']:<40} from {', '.join(s['from'])}")
    for w in data.get("warnings", []):
        click.echo(f"{w['severity']}: {w['code']}: {w['message']}")


def _print_patches_info(data: dict) -> None:
    pat = data.get("patches")
    if pat:
        click.echo(f"patches: {pat['count']} from {len(pat['by_pattern'])} patterns")
        by_chars = pat.get("by_characters", {})
        if by_chars:
            click.echo("  by characters: " + ", ".join(f"{n} of {k}" for k, n in by_chars.items()))
        for name, n in pat["by_pattern"].items():
            click.echo(f"  {name:<32} {n}")
    con = data.get("connectivity")
    if con:
        kinds = ", ".join(f"{k} {n}" for k, n in con["by_kind"].items())
        click.echo(f"connectivity: {con['entries']} entries ({kinds})")
        for kind, cases in con["by_case"].items():
            click.echo(f"  {kind:<9} by case: " + "  ".join(f"{c}:{n}" for c, n in cases.items()))
        click.echo(f"  dead ends (no temporal successor): {len(con['dead_ends'])}"
                   + (f"  {', '.join(con['dead_ends'][:8])}{' ...' if len(con['dead_ends']) > 8 else ''}"
                      if con["dead_ends"] else ""))
        click.echo(f"  largest strongly connected component: {con['largest_scc_size']} of {con['patches']} patches"
                   f" ({con['scc_count']} components)")


def _print_hits_info(data: dict) -> None:
    hits = data.get("hits")
    if hits:
        w = hits["worst"]
        click.echo(f"hits that land: {hits['landing']} of {hits['count']} ({100 * hits['share']:.1f} %) within "
                   f"{hits['within_m']:g} m of the struck bones; farthest {w['distance_m']:.2f} m ({w['where']})")


def _print_scene_info(data: dict) -> None:
    click.echo(f"scene {data['file']}  ({data['fps']:g} fps, frames {data['start']:g}..{data['end']:g})")
    click.echo(f"characters: {data['characters']}")
    joins = ", ".join(f"{k} {n}" for k, n in sorted(data["events_by_join"].items()))
    click.echo(f"events: {data['events']} ({joins}) using {data['patches_used']} patches")
    by_chars = data.get("events_by_characters", {})
    if len(by_chars) > 1 or any(k != 2 for k in by_chars):
        click.echo("  by characters: " + ", ".join(f"{n} of {k}" for k, n in by_chars.items()))
    click.echo(f"character-time inside an interaction: {100 * data['interaction_share']:.1f} %")
    if data.get("skating"):
        sk = data["skating"]
        sample = f", read on {sk['poses_read']:,} of {sk['poses']:,} poses" if sk["poses_read"] < sk["poses"] else ""
        click.echo(f"foot skating: {100 * sk['scene']:.1f} % of contact frames, library's own clips "
                   f"{100 * sk['library']:.1f} %" + (f" ({sk['ratio']:.2f} times)" if sk["ratio"] is not None else "")
                   + sample)
    _print_hits_info(data)
    for name, n in list(data["events_by_patch"].items())[:10]:
        click.echo(f"  {name:<32} {n}")
    opp = data["opponents_per_character"]
    click.echo(f"distinct opponents per character: {data['distinct_opponents_mean']:.2f} on average "
               f"(most {max(opp.values(), default=0)}, {sum(1 for n in opp.values() if not n)} never fought)")
    for kind in ("arrivals", "departures"):
        who = data[kind]
        click.echo(f"{kind}: {len(who)}" + (": " + ", ".join(f"{n} {t:g} s" for n, t in who.items()) if who else ""))
    down = data["eliminations"]
    click.echo(f"eliminations: {len(down)}" + (": " + ", ".join(
        f"{n} down {v['down']:g} s" + (f", removed {v['removed']:g} s" if v["removed"] is not None else "")
        for n, v in down.items()) if down else ""))
    click.echo("layers: " + ", ".join(Path(p).name for p in data["layers"]))


@main.command("info")
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
@click.option("--skating-poses", type=click.IntRange(min=0), default=api.SKATING_POSES, show_default=True,
              help="A scene's foot skating is read through UsdSkel on about this many poses, frame pairs spread over "
                   "every character (about 20,000 a second); 0: every frame of every character.")
@_user_errors
def info_cmd(file: Path, as_json: bool, skating_poses: int) -> None:
    """What a stage holds: a library's clips, units, poses, graph, patches and connectivity; or a scene's."""
    data = api.info(file, skating_poses=skating_poses or None)
    if as_json:
        click.echo(json.dumps(data, indent=2))
    elif data.get("kind") == "scene":
        _print_scene_info(data)
    else:
        _print_library_info(data)
        _print_patches_info(data)
        _print_hits_info(data)


@main.command("check")
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@_user_errors
def check_cmd(file: Path) -> None:
    """Validate a stage: USD's validators plus the project's invariants. Exit 1 on errors."""
    issues = api.check(file)
    errors = [i for i in issues if i.is_error]
    if issues:
        click.echo(api.format_issues(issues))
    warnings = [i for i in issues if i.severity == "warning"]
    click.echo(f"{file}: {len(errors)} errors, {len(warnings)} warnings")
    if errors:
        sys.exit(1)


@main.group()
def patches() -> None:
    """Interaction patches: PatternLists searched into ranked patches of two to four characters."""


@patches.command("build")
@click.argument("library_file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--patterns", required=True, multiple=True,
              type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="TOML patterns file (repeat for several: their patterns together).")
@click.option("--top", "top_k", type=click.IntRange(min=1), default=None, help="Best K patches per pattern.")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Local worker processes (default: all cores; 1 runs in this process).")
@click.option("--scheduler", default=None, help="Dask distributed scheduler address (tcp://host:port).")
@_user_errors
def patches_build(library_file: Path, patterns: tuple[Path, ...], top_k, workers, scheduler) -> None:
    """Search every pattern and write the library's patches layer (replacing only that layer)."""
    if workers and scheduler:
        raise click.UsageError("--workers and --scheduler are exclusive")
    found = api.build_patches(library_file, patterns, top_k=top_k, workers=workers, scheduler=scheduler,
                              say=click.echo)
    n_pat = len({p.pattern for p in found})
    click.echo(f"wrote {len(found)} patches for {n_pat} patterns into {library_file}")


@patches.command("export")
@click.argument("library_file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.argument("patch_name")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path))
@_user_errors
def patches_export(library_file: Path, patch_name: str, output: Path) -> None:
    """Write one patch as a standalone two-character stage."""
    out = api.export_patch(library_file, patch_name, output)
    click.echo(f"wrote {out}")


@main.command("connect")
@click.argument("library_file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--r-tolerance", type=click.FloatRange(min=0), default=0.15, show_default=True,
              help="Relative distance tolerance (m) for a MATCH.")
@click.option("--angle-tolerance", type=click.FloatRange(min=0), default=15.0, show_default=True,
              help="Relative orientation tolerance (degrees) for a MATCH.")
@_user_errors
def connect_cmd(library_file: Path, r_tolerance: float, angle_tolerance: float) -> None:
    """Build the patches' connectivity table (replacing only the connectivity layer)."""
    data = api.connect(library_file, r_tolerance=r_tolerance, angle_tolerance=angle_tolerance)
    kinds = ", ".join(f"{k} {n}" for k, n in data["by_kind"].items())
    click.echo(f"wrote {data['entries']} entries ({kinds}) for {data['patches']} patches into {library_file}; "
               f"{len(data['dead_ends'])} dead ends, largest strongly connected component {data['largest_scc_size']}")


def _arena_option(value: str | None) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        w, d = (float(v) for v in value.split(","))
    except ValueError:
        raise click.BadParameter(f"expected W,D in metres, got {value!r}") from None
    if w <= 0 or d <= 0:
        raise click.BadParameter(f"arena sizes must be positive, got {value!r}")
    return w, d


def _weights_option(value: str | None) -> tuple[float, float, float] | None:
    if value is None:
        return None
    try:
        w = tuple(float(v) for v in value.split(","))
    except ValueError:
        w = ()
    if len(w) != 3:
        raise click.BadParameter(f"expected DENSITY,USAGE,PREFERENCE weights, got {value!r}")
    return w


def _character_options(required: bool):
    """--character, --roles and --height-range, as compose and retarget share them."""
    def apply(f):
        for opt in reversed((
            click.option("--character", "character", multiple=True, required=required,
                         metavar="ASSET.usd[:/Prim][=WEIGHT]",
                         help="A UsdSkel character asset (SkelRoot with a Skeleton and skinned meshes) the "
                              "characters are retargeted onto, its share of the crowd by WEIGHT; repeatable."),
            click.option("--roles", "roles", type=click.Path(dir_okay=False, path_type=Path), default=None,
                         help="Role map (TOML) naming the --character assets' joints where names and topology do "
                              "not tell."),
            click.option("--height-range", default=None, metavar="LOW,HIGH",
                         help="With --character: a uniform height factor per character, e.g. 0.92,1.08 "
                              "(deterministic from the seed)."),
        )):
            f = opt(f)
        return f
    return apply


@main.command("compose")
@click.argument("library_file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Scene root layer (.usda); its layers are written beside it.")
@click.option("--characters", type=click.IntRange(min=2), default=50, show_default=True)
@click.option("--seconds", type=click.FloatRange(min=0, min_open=True), default=20.0, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--prefer", multiple=True, metavar="[T:]ACTION=W",
              help="Prefer patches with ACTION (weight W), from T seconds on; repeatable.")
@click.option("--hero", is_flag=True, help="One character fights successive opponents.")
@click.option("--arena", default=None, metavar="W,D", help="Arena size in metres (default: ~4 m² per character).")
@click.option("--weights", default=None, metavar="WD,WF,WU",
              help="Eq. 1 weights of density, usage, preference (default 10,1000,10000).")
@click.option("--baked", is_flag=True, help="Bake every joint sample instead of reusing unit motion (value clips).")
@click.option("--arrivals", type=float, default=None, metavar="F",
              help="Share of the characters that walk in from an arena edge after the start (default 0.2).")
@click.option("--departures", type=float, default=None, metavar="F",
              help="Share that walk off the arena once a fight is over, then are gone (default 0).")
@click.option("--switching", type=float, default=None, metavar="F",
              help="0..1: how much characters change partners and join others' fights, one against two "
                   "(default 0.5; 0 keeps pairs together).")
@click.option("--eliminate", type=float, default=None, is_flag=False, flag_value=1.0, metavar="[CHANCE]",
              help="A knocked-down character stays down with this chance (alone: 1); in hero mode every defeated "
                   "challenger leaves.")
@click.option("--remove-after", type=float, default=None, metavar="SECONDS",
              help="An eliminated character is removed after lying this long (default: it stays on the ground).")
@click.option("--density", type=float, default=None, metavar="PER_M2",
              help="Characters per m² of the default arena (default 0.25; ignored with --arena).")
@click.option("--instanceable", is_flag=True,
              help="Instanceable characters: one instanced prototype in Hydra viewers (usdview), lighter for big "
                   "crowds, but Blender shows one static figure. Default: every character its own SkelRoot, played "
                   "by every UsdSkel consumer.")
@click.option("--tile", type=float, default=None, metavar="SIZE",
              help="Battle scale: an arena at least two tiles across is composed as SIZE m tiles separated by "
                   "empty lanes, each tile's animation in its own layer (default 40).")
@click.option("--workers", type=int, default=None,
              help="Local processes composing and writing the tiles (default: all cores; 1 runs in this process).")
@click.option("--scheduler", default=None, metavar="ADDR",
              help="Dask distributed scheduler (tcp://host:port) composing and writing the tiles.")
@_character_options(required=False)
@click.option("--plant-feet/--no-plant-feet", default=True, show_default=True,
              help="Keep feet planted in the source fixed through junction blends and placement changes "
                   "(--no-plant-feet: smaller clip files, more foot skating).")
@_user_errors
def compose_cmd(library_file: Path, output: Path, characters, seconds, seed, prefer, hero, arena, weights,
                baked, arrivals, departures, switching, eliminate, remove_after, density, instanceable, tile, workers,
                scheduler, character, roles, height_range, plant_feet) -> None:
    """Compose a crowd of interacting characters and write it as a layered USD scene."""
    if workers is not None and scheduler is not None:
        raise click.UsageError("--workers and --scheduler are exclusive")
    res = api.compose(library_file, output, characters=characters, seconds=seconds, seed=seed, prefer=list(prefer),
                      hero=hero, arena=_arena_option(arena), weights=_weights_option(weights), reuse=not baked,
                      instanceable=instanceable, arrivals=arrivals, departures=departures, switching=switching,
                      eliminate=eliminate, remove_after=remove_after, density=density, tile=tile, workers=workers,
                      scheduler=scheduler, character=list(character) or None, roles=roles, height_range=height_range,
                      plant_feet=plant_feet)
    r, sc = res.report, res.scene
    joins: dict[str, int] = {}
    for e in sc.events:
        joins[e.join] = joins.get(e.join, 0) + 1
    click.echo(f"composed {len(sc.characters)} characters x {sc.frames} frames: {len(sc.events)} events ("
               + ", ".join(f"{k} {n}" for k, n in sorted(joins.items())) + ")")
    if res.retarget is not None:
        _echo_retargeted(f"wrote {res.retarget.report.root}: retargeted", res.retarget.report)
        return
    form = "reused (value clips)" if r.reuse else "baked"
    click.echo(f"wrote {r.root} [{form}]: {r.size_summary()}")
    per_tile = [k for k in r.layers if k.rpartition("_t")[2].isdigit()]   # a tiled scene's anim_t00...
    for kind, path in r.layers.items():
        if kind not in per_tile:
            click.echo(f"  {kind:<15} {path}")
    if per_tile:
        anims = [r.layers[k] for k in per_tile if k.startswith("anim_")]
        click.echo(f"  {'tiles':<15} {len(anims)}, each in its own layers: {anims[0].name} .. {anims[-1].name}"
                   + (" (+ clip assets)" if len(per_tile) > len(anims) else ""))


@main.command("retarget")
@click.argument("scene_file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@_character_options(required=True)
@click.option("--seed", type=int, default=None, help="Seed of the asset and height choice (default: the scene's).")
@click.option("--no-strikes", is_flag=True, help="Do not drive attacks onto the retargeted opponents (IK).")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="New scene root layer (.usda); the original scene is left untouched.")
@_user_errors
def retarget_cmd(scene_file: Path, character, roles, height_range, seed, no_strikes, output: Path) -> None:
    """Rebind a composed scene's characters to studio character assets, in new layers."""
    res = api.retarget(scene_file, output, character=list(character), roles=roles, height_range=height_range,
                       seed=seed, strikes=not no_strikes)
    r = res.report
    _echo_retargeted(f"retargeted {r.characters} characters x {r.frames} frames", r)


def _echo_retargeted(head: str, r) -> None:
    """A retargeted scene's summary line (assets, heights, form) and its layers."""
    shares = ", ".join(f"{n} x {label}" for label, n in r.per_asset.items())
    form = "each asset's units shared (value clips)" if r.reuse else "animation baked"
    click.echo(f"{head} onto {shares} (heights {r.heights[0]:.3f}..{r.heights[1]:.3f}; {form})")
    for kind, path in r.layers.items():
        click.echo(f"  {kind:<15} {path}")


def _frames_option(value: str | None) -> tuple[int, int] | None:
    if value is None:
        return None
    try:
        a, b = (int(v) for v in value.split(":"))
    except ValueError:
        raise click.BadParameter(f"expected A:B frame numbers, got {value!r}") from None
    if b < a:
        raise click.BadParameter(f"end frame {b} is before start frame {a}")
    return a, b


def _size_option(value: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected WxH, got {value!r}") from None
    if w < 16 or h < 16:
        raise click.BadParameter("the image must be at least 16x16")
    return w, h


@main.command("preview")
# FILE and -o are checked by the preview itself: a one-line error naming the file, exit 1
@click.argument("file", type=click.Path(path_type=Path))
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), help="Output folder.")
@click.option("--frames", default=None, help="Frame range A:B (time codes, inclusive, within the stage's).")
@click.option("--size", default="1280x720", show_default=True, help="Image size WxH.")
@click.option("--gif", is_flag=True,
              help="Also write preview.gif, the frame size divided by a whole factor to at most 640 px wide. A shot "
                   "over 150 frames is at most 480 px wide and, without --frames, keeps every k-th frame (at most "
                   "150, played at the shot's speed); with --frames every frame is kept.")
@click.option("--sheet", is_flag=True, help="Also write sheet.png, a contact sheet of up to 24 evenly spaced frames.")
@click.option("--camera", type=click.Choice(["auto", "top", "orbit"]), default="auto", show_default=True)
@click.option("--format", "fmt", type=click.Choice(["png", "exr"]), default="png", show_default=True)
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Processes rendering the frames (default: all CPUs for 48 frames or more, else 1).")
@click.option("--library-sheets", is_flag=True,
              help="For a library, instead of frames: library_NN.png, every action unit at its key frame, and "
                   "(with a patches layer) patches_NN.png, every patch at its first strike's impact, both actors.")
@_user_errors
def preview_cmd(file: Path, output: Path, frames, size, gif, sheet, camera, fmt, workers, library_sheets) -> None:
    """Render preview frames of any UsdSkel stage (and sheets of a library) with OpenImageIO."""
    written = api.preview(file, output, frames=_frames_option(frames), size=_size_option(size), gif=gif,
                          sheet=sheet, camera=camera, fmt=fmt, library_sheets=library_sheets, workers=workers)
    seq = [p for p in written if p.name.startswith("frame_")]
    if seq:
        click.echo(f"wrote {len(seq)} frames {seq[0]}" + (f" .. {seq[-1].name}" if len(seq) > 1 else ""))
    for p in written:
        if not p.name.startswith("frame_"):
            click.echo(f"wrote {p}")


@main.command("package")
# FILE and the outputs are checked by the packager: a one-line error naming the file, exit 1
@click.argument("file", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="The package: a .usdz file.")
@click.option("--folder", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Instead of a .usdz, a plain folder (absent or empty) holding the layers.")
@_user_errors
def package_cmd(file: Path, output: Path | None, folder: Path | None) -> None:
    """Package a stage and every layer it needs (the library's too) into one .usdz or folder, with USD's UsdUtils."""
    if (output is None) == (folder is None):
        raise click.UsageError("give exactly one of -o/--output FILE.usdz and --folder DIR")
    rep = api.package(file, folder if folder is not None else output, folder=folder is not None)
    click.echo(f"wrote {rep.output}: {len(rep.files)} files, {rep.bytes / 1e6:.2f} MB "
               f"(sources {rep.source_bytes / 1e6:.2f} MB); open {rep.output / rep.root if folder else rep.output}")


@main.command("demo")
@click.option("-o", "--output", default="demo_out", show_default=True, type=click.Path(file_okay=False, path_type=Path))
@click.option("--characters", type=click.IntRange(min=2), default=50, show_default=True, help="Characters composed.")
@click.option("--seconds", type=click.FloatRange(min=0, min_open=True), default=20.0, show_default=True,
              help="Scene length.")
@click.option("--seed", type=int, default=0, show_default=True)
@_user_errors
def demo_cmd(output: Path, characters: int, seconds: float, seed: int) -> None:
    """The whole pipeline on the built-in library: build, info, check, patches, connect, compose, preview."""
    api.demo(output, characters=characters, seconds=seconds, seed=seed, echo=click.echo)


if __name__ == "__main__":
    main()
