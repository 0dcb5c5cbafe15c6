"""Robust certificates: the largest scale of a box around a nominal point that is certified.

Like MATLAB's ``robstab``, but proved: for a unit box U of some keys around a nominal point
p0 (p0 in U), the box at scale s is ``p0 + s (U - p0)`` (s = 1: U itself, s = 0: the nominal
point).  :func:`robust_margin` bisects on s with :func:`passivity_cert.box.certify.certify_box`
deciding every scale:

* the **lower bound** is the largest scale whose box is certified (every check proved for
  every point of it);
* the **upper bound** is the smallest scale at which a check fails at a point of the box's
  boundary (a vertex where the point check fails: a true counterexample, just outside the
  certified box), reported with that point (the **worst-case parameter**, the destabilising
  values of robstab) and the failing checks; None when no failing point was found up to the
  largest scale tried (a box that is only "not proved" is not an upper bound);
* the gap is the difference.  Scales between the bounds are undecided: not proved, and no
  counterexample found.

``GROUP_BOX`` is the research group's uncertainty (``solve_nivp``, ``strikeslip.py``,
``get_nominal()``): the observer's nominal model off from the plant by up to +-10 % in the
shear modulus, density and out-of-plane length and by up to -20 % in the damping ratio, i.e.
the nominal-model factors in [0.9, 1.1]^3 x [0.8, 1] around the exact model (factors 1); its
vertex (1.1, 1.1, 1.1, 0.8) is the group's own nominal model.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from passivity_cert.box.certify import BoxCertificate, certify_box
from passivity_cert.box.keys import BoxAxis, ParameterBox
from passivity_cert.model.errors import ParameterError
from passivity_cert.results import jsonable

__all__ = ["GROUP_BOX", "GROUP_NOMINAL", "RobustMargin", "ScaleStep", "render_robust",
           "robust_margin", "scaled_box"]

GROUP_BOX = ParameterBox((BoxAxis("fault.nominal_shear_modulus", 0.9, 1.1),
                          BoxAxis("fault.nominal_density", 0.9, 1.1),
                          BoxAxis("fault.nominal_length", 0.9, 1.1),
                          BoxAxis("fault.nominal_damping", 0.8, 1.0)))
"""The research group's uncertainty box (module docstring)."""
GROUP_NOMINAL = {a.key: 1.0 for a in GROUP_BOX.axes}
"""Its nominal point: the observer's model equal to the plant."""
# Keys that may be 0 (every other key of a robust box must stay > 0).
_NON_NEGATIVE = frozenset({"fault.damping_ratio", "fault.nominal_damping"})


def scaled_box(unit: ParameterBox, nominal: Mapping[str, float], scale: float) -> ParameterBox:
    """``nominal + scale (unit - nominal)`` per axis."""
    return ParameterBox(tuple(BoxAxis(a.key, nominal[a.key] + scale * (a.lo - nominal[a.key]),
                                      nominal[a.key] + scale * (a.hi - nominal[a.key]))
                              for a in unit.axes))


def _domain(unit: ParameterBox, nominal: Mapping[str, float]) -> float:
    """The largest scale keeping every key in its domain (> 0, or >= 0 for a damping)."""
    top = math.inf
    for a in unit.axes:
        p = nominal[a.key]
        if a.lo < p and p > 0:
            room = p / (p - a.lo)
            top = min(top, room if a.key in _NON_NEGATIVE else room * (1 - 2.0**-20))
    return top


@dataclass(frozen=True)
class ScaleStep:
    """One scale tried: its verdict, the checks that failed and a failing vertex (if any)."""

    scale: float
    certified: bool
    failed: tuple[str, ...]
    failing_point: dict[str, float] | None
    failing_checks: tuple[str, ...]


@dataclass(frozen=True)
class RobustMargin:
    """The scale margin of a unit box (module docstring).

    Attributes
    ----------
    lower : float or None
        Largest certified scale (None: not even the nominal point is certified).
    upper : float or None
        Smallest scale with a failing vertex (None: none found up to ``steps[-1]``).
    failing_point, failing_checks
        The worst-case parameter at ``upper`` and the checks failing there.
    unit : BoxCertificate
        The certificate of the unit box (scale 1).
    steps : tuple of ScaleStep
        Every scale tried, in order.
    cpu_s : float
        Process CPU time of the whole analysis.
    """

    unit_box: ParameterBox
    nominal: dict[str, float]
    lower: float | None
    upper: float | None
    failing_point: dict[str, float] | None
    failing_checks: tuple[str, ...]
    unit: BoxCertificate
    steps: tuple[ScaleStep, ...] = field(default=())
    cpu_s: float = 0.0

    @property
    def certified(self) -> bool:
        """The unit box itself is certified."""
        return self.unit.certified

    @property
    def gap(self) -> float | None:
        if self.lower is None or self.upper is None:
            return None
        return self.upper - self.lower

    def to_dict(self) -> dict[str, Any]:
        return {"unit_box": self.unit_box.to_dict(), "nominal": self.nominal,
                "operator": self.unit.certificate.operator,
                "certified_at_unit_scale": self.certified, "lower_scale": self.lower,
                "upper_scale": self.upper, "gap": self.gap,
                "worst_case_parameter": self.failing_point,
                "failing_checks": list(self.failing_checks),
                "steps": [{"scale": st.scale, "certified": st.certified,
                           "failed": list(st.failed), "failing_point": st.failing_point,
                           "failing_checks": list(st.failing_checks)} for st in self.steps],
                "cpu_s": self.cpu_s, "unit_certificate": self.unit.to_dict()}

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(jsonable(self.to_dict()), indent=indent, allow_nan=False)


def _step(scale: float, result: BoxCertificate) -> ScaleStep:
    points = [(c.id, c.witness["vertex"]) for c in result.certificate.failed
              if c.witness and isinstance(c.witness.get("vertex"), dict)]
    point = points[0][1] if points else None
    return ScaleStep(scale, result.certified, tuple(c.id for c in result.certificate.failed),
                     point, tuple(i for i, v in points if v == point))


def robust_margin(path: str | Path | None, unit: ParameterBox, nominal: Mapping[str, float], *,
                  overrides: Mapping[str, Any] | None = None,
                  checks: Iterable[str] | None = None, tolerance: float = 1.0 / 16,
                  max_scale: float = 4.0,
                  progress: Callable[[str], None] | None = None) -> RobustMargin:
    """Bisect on the scale of ``unit`` around ``nominal`` (module docstring).

    Parameters
    ----------
    path, overrides, checks
        As for :func:`passivity_cert.box.certify.certify_box`.
    unit : ParameterBox
        The unit box; ``nominal`` gives a value inside it for every axis.
    tolerance : float
        Stop when the undecided gap between a certified and a failing scale is below this.
    max_scale : float
        Largest scale tried when the unit box is certified (also capped by the keys' domain).
    progress : callable or None
        Called with one line per scale decided (e.g. the CLI's stderr progress).

    Raises
    ------
    ParameterError
        For a nominal point outside the unit box, or what :func:`certify_box` raises.
    """
    start = time.process_time()
    for a in unit.axes:
        if a.key not in nominal or not a.lo <= nominal[a.key] <= a.hi:
            raise ParameterError(a.key, f"the nominal point must lie in the unit box "
                                        f"[{a.lo:g}, {a.hi:g}]")
    wanted = None if checks is None else tuple(checks)
    top = min(max_scale, _domain(unit, nominal))
    steps: list[ScaleStep] = []
    results: dict[float, BoxCertificate] = {}

    def decide(scale: float) -> ScaleStep:
        results[scale] = certify_box(path, scaled_box(unit, nominal, scale),
                                     overrides=overrides, checks=wanted)
        steps.append(_step(scale, results[scale]))
        if progress is not None:
            verdict = "certified" if steps[-1].certified else \
                "not certified (" + ", ".join(steps[-1].failed) + ")"
            progress(f"robust: scale {scale:g} {verdict}, {time.process_time() - start:.1f} "
                     f"CPU s so far")
        return steps[-1]

    lo: float | None
    first = decide(1.0)
    if first.certified:
        lo, hi = 1.0, None
        while hi is None and lo < top:
            scale = min(2 * lo, top)
            if decide(scale).certified:
                lo = scale
            else:
                hi = scale
    else:
        hi = 1.0
        lo = 0.0 if decide(0.0).certified else None
    while lo is not None and hi is not None and hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        if decide(mid).certified:
            lo = mid
        else:
            hi = mid
    failing = sorted((st for st in steps if st.failing_point is not None),
                     key=lambda st: st.scale)
    worst = failing[0] if failing else None
    return RobustMargin(unit_box=unit, nominal=dict(nominal), lower=lo,
                        upper=None if worst is None else worst.scale,
                        failing_point=None if worst is None else worst.failing_point,
                        failing_checks=() if worst is None else worst.failing_checks,
                        unit=results[1.0], steps=tuple(steps),
                        cpu_s=time.process_time() - start)


def render_robust(result: RobustMargin) -> str:
    """The readable report of ``check --robust``."""
    unit = result.unit_box.label()
    lines = [f"robust certificate: unit box {unit} around "
             + ", ".join(f"{k} = {v:g}" for k, v in result.nominal.items()),
             f"operator: {(result.unit.certificate.operator or {}).get('statement', '-')}",
             f"unit box (scale 1): {'CERTIFIED' if result.certified else 'NOT CERTIFIED'}"
             + ("" if result.certified else " (failed: "
                + ", ".join(c.id for c in result.unit.certificate.failed) + ")")]
    if result.lower is None:
        lines.append("lower bound: none (the nominal point itself is not certified)")
    else:
        box = scaled_box(result.unit_box, result.nominal, result.lower)
        lines.append(f"lower bound: scale {result.lower:g} certified (every check proved for "
                     f"every point of {box.label()})")
    if result.upper is None:
        lines.append("upper bound: none (no failing point found up to the largest scale "
                     "tried)")
    else:
        point = ", ".join(f"{k} = {v:.6g}" for k, v in (result.failing_point or {}).items())
        lines.append(f"upper bound: scale {result.upper:g}: {', '.join(result.failing_checks)} "
                     f"fails at the point {point} (worst-case parameter)")
    if result.gap is not None:
        lines.append(f"gap: {result.gap:g} (undecided between the bounds)")
    lines.append("scales tried: " + ", ".join(
        f"{st.scale:g} {'certified' if st.certified else 'not certified'}"
        for st in result.steps))
    lines.append(f"CPU time: {result.cpu_s:.1f} s")
    return "\n".join(lines) + "\n"
