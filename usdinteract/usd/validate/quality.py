"""Rules on how a scene plays: hits that land (usd.strikes), feet that do not skate (usd.scene_quality)."""

from __future__ import annotations

from pxr import Sdf, Usd
from pxr import UsdValidation as V

from .. import names as N
from .findings import PREFIX, _warn

STRIKES = PREFIX + "HitsLand"

SKATING = PREFIX + "SceneSkating"


def strike_errors(stage: Usd.Stage) -> list[V.ValidationError]:
    """Info: the share of hit reactions whose blow lands within 0.15 m of the struck bones; a warning below 97 %."""
    from ...patches.strikes import HIT_REACH, LAND_SHARE
    from ..strikes import landing_share, patch_strikes, scene_strikes

    scene = bool(stage.GetPrimAtPath(N.CHARACTERS))
    strikes = scene_strikes(stage) if scene else patch_strikes(stage)
    share = landing_share(strikes)
    if share is None:
        return []
    what = "scene's" if scene else "patches'"
    msg = (f"{sum(s.lands for s in strikes)} of the {what} {len(strikes)} hits ({100 * share:.1f} %) land within "
           f"{HIT_REACH:g} m of the struck bones")
    if share >= LAND_SHARE:
        return [V.ValidationError("HitsLand", V.ValidationErrorType.Info, [V.ValidationErrorSite(stage, Sdf.Path("/"))],
                                  msg)]
    worst = sorted((s for s in strikes if not s.lands), key=lambda s: -s.distance)[:3]
    told = "; ".join(f"{s.where} ({s.attack} -> {s.reaction}) {s.distance:.2f} m" for s in worst)
    return [_warn("HitsMiss", stage, "/", f"{msg}, below {100 * LAND_SHARE:g} %: the partner reacts to blows that "
                  f"do not reach; worst: {told}")]



def skating_errors(stage: Usd.Stage) -> list[V.ValidationError]:
    """A warning when the scene's feet slide more often than SKATING_RATIO times its library's own clips."""
    from ..scene_quality import SKATING_RATIO, scene_skating, skating_summary

    m = scene_skating(stage)
    if m is None or m.ratio is None or m.ratio <= SKATING_RATIO:
        return []
    return [_warn("FootSkating", stage, N.CHARACTERS, f"{skating_summary(m)}; more than {SKATING_RATIO:g} times")]


