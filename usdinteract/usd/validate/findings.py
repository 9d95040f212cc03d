"""What the validators report: the Issue a check returns, and the ValidationError sites the rules build."""

from __future__ import annotations

from dataclasses import dataclass

from pxr import Sdf, Usd
from pxr import UsdValidation as V

PREFIX = "usdInteractValidators:"
KEYWORD = "UsdInteractValidators"

_SEVERITY = {V.ValidationErrorType.Error: "error", V.ValidationErrorType.Warn: "warning",
             V.ValidationErrorType.Info: "info"}


@dataclass(frozen=True)
class Issue:
    """One finding: ``severity`` error/warning/info, the validator's name, a message, the prim/site path."""

    severity: str
    validator: str
    message: str
    site: str = ""

    @property
    def is_error(self) -> bool:
        return self.severity == "error"

    def __str__(self) -> str:
        where = f" <{self.site}>" if self.site else ""
        return f"{self.severity.upper():7s} {self.validator}{where}: {self.message}"



def _err(name: str, stage: Usd.Stage, path: str | Sdf.Path, msg: str) -> V.ValidationError:
    site = V.ValidationErrorSite(stage, Sdf.Path(str(path)))
    return V.ValidationError(name, V.ValidationErrorType.Error, [site], msg)


def _layer_err(name: str, layer: Sdf.Layer, msg: str) -> V.ValidationError:
    site = V.ValidationErrorSite(layer, Sdf.Path.absoluteRootPath)
    return V.ValidationError(name, V.ValidationErrorType.Error, [site], msg)



def _warn(name: str, stage: Usd.Stage, path: str | Sdf.Path, msg: str) -> V.ValidationError:
    site = V.ValidationErrorSite(stage, Sdf.Path(str(path)))
    return V.ValidationError(name, V.ValidationErrorType.Warn, [site], msg)



def _targets(prim: Usd.Prim, name: str) -> list[Sdf.Path]:
    r = prim.GetRelationship(name)
    return list(r.GetTargets()) if r else []


def _check_target(stage, owner, rel_name, want_type, want_label, out, exactly_one=True) -> Usd.Prim | None:
    targets = _targets(owner, rel_name)
    if exactly_one and len(targets) != 1:
        out.append(_err("BadRelationship", stage, owner.GetPath(),
                        f"{rel_name} must target exactly one {want_label}, has {len(targets)}"))
        return None
    for t in targets:
        p = stage.GetPrimAtPath(t)
        if not p:
            out.append(_err("MissingTarget", stage, owner.GetPath(), f"{rel_name} targets missing prim {t}"))
        elif not (p.GetTypeName() == want_type if isinstance(want_type, str) else p.IsA(want_type)):
            out.append(_err("WrongTargetType", stage, owner.GetPath(),
                            f"{rel_name} targets {t} of type {p.GetTypeName() or 'none'}, expected {want_label}"))
        else:
            return p
    return None


def _sample_range(anim: Usd.Prim) -> tuple[float, float] | None:
    times: list[float] = []
    for name in ("translations", "rotations", "scales"):
        a = anim.GetAttribute(name)
        if a:
            times.extend(a.GetTimeSamples())
    return (min(times), max(times)) if times else None



def format_issues(issues: list[Issue]) -> str:
    """A readable list, one issue per line, with a summary line at the end."""
    if not issues:
        return "no issues"
    lines = [str(i) for i in issues]
    n_err = sum(i.severity == "error" for i in issues)
    lines.append(f"{len(issues)} issue(s), {n_err} error(s)")
    return "\n".join(lines)


def has_errors(issues: list[Issue]) -> bool:
    return any(i.is_error for i in issues)

