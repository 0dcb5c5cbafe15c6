"""A4, A5, (cond1) and Lemma 1 over a parameter box, in interval arithmetic.

The friction checks read every bound from the law's closed-form infimum
(``FrictionLaw.margin_infimum``, :func:`passivity_cert.checks.sector.element_bounds`,
:func:`passivity_cert.checks.passivity_maps.psi_infimum`), which accepts balls for its parameters
and
then encloses the bound for every point of the ball.  Here the balls are the box's intervals
(:meth:`passivity_cert.box.keys.BoxModel.friction_groups`), so each enclosure holds for every
parameter set of the box, and a comparison proved on it (python-flint arb: true only when it
holds for every pair of points of the balls) proves the condition over the whole box.  A
condition monotone in a gain (cond1: lambda > bound) is thereby decided at the gain's lower end
against the bound's upper end.  The checks return no witness on failure: the caller evaluates
the point checks at the vertices (:mod:`passivity_cert.box.certify`).
"""

from __future__ import annotations

import math

import numpy as np
from flint import arb

from passivity_cert.box.keys import BoxModel
from passivity_cert.checks.passivity_maps import psi_infimum
from passivity_cert.checks.sector import element_bounds
from passivity_cert.results import Check, Margin, Status
from passivity_cert.verify.enclosure import PRECISION, lower, nearest, point, precision, upper

__all__ = ["check_cond1_lambda_delta", "check_cond1_lambda_v", "check_integral_gain",
           "check_lemma1", "check_mu_min", "check_sector"]


def _method(model: BoxModel, what: str) -> str:
    law = type(model.reference.friction)
    return (f"over the box: {what}, enclosed in interval arithmetic with the box's intervals "
            f"as balls (python-flint arb, {PRECISION} bits) from the closed form of "
            f"{law.__name__}: {law.reduction}")


def _ends(ball: arb | None) -> list[float]:
    return [math.inf, math.inf] if ball is None else [lower(ball), upper(ball)]


def _either(value: arb | None, default: arb | None) -> arb | None:
    """``value`` unless it is None (an omitted declared constant), else ``default``."""
    return default if value is None else value


def _tightest(model: BoxModel) -> tuple[arb, arb | None]:
    """inf of mu A (A4) and sup of the chord slope (A5, None: unbounded) over the box."""
    law = type(model.reference.friction)
    mu, chord = None, None
    bounded = True
    for g in model.friction_groups():
        mu_inf, chord_sup, _ = element_bounds(law, g)
        mu = mu_inf if mu is None else mu.min(mu_inf)
        bounded = bounded and bool(chord_sup.is_finite())
        chord = chord_sup if chord is None else chord.max(chord_sup)
    return mu, chord if bounded else None


def _check(check_id: str, ok: bool, absolute: float, relative: float, units: str,
           method: str, detail: str, values: dict) -> Check:
    return Check(id=check_id, status=Status.PASS if ok else Status.FAIL,
                 margin=Margin(absolute, relative, units), method=method, detail=detail,
                 values=values)


def _relative(absolute: float, size: float) -> float:
    if size == 0 or not math.isfinite(size):
        return 0.0 if absolute == 0 else math.copysign(math.inf if size == 0 else 0.0,
                                                       absolute)
    return absolute / abs(size)


def check_mu_min(model: BoxModel) -> Check:
    """A4_mu_min over the box: mu_min > 0 and mu_min <= inf of mu A for every point."""
    ref = model.reference
    with precision():
        tight, _ = _tightest(model)
        declared = model.scalar("control.mu_min", ref.mu_min)
        mu_min = tight if declared is None else declared
        ok = bool(mu_min > 0 and (declared is None or declared <= tight))
        absolute = lower(tight) if declared is None else lower(tight - declared)
    source = "omitted: the tightest value of each point" if declared is None else \
        f"declared, {_ends(declared)}"
    detail = (f"inf over slips and the box of mu A in {_ends(tight)}; mu_min {source}"
              + ("" if ok else "; not proved > 0 and <= that infimum at every point"))
    return _check("A4_mu_min", ok, absolute, _relative(absolute, nearest(tight)),
                  "mu A (A per unit area)", _method(model, "inf over x1 >= 0 of mu A per "
                                                   "distinct element"), detail,
                  {"tightest_mu_min_enclosure": _ends(tight), "declared": declared is not None})


def check_sector(model: BoxModel) -> Check:
    """A5_sector over the box: l_v >= 0 and l_delta >= the chord supremum at every point."""
    ref = model.reference
    with precision():
        _, chord = _tightest(model)
        l_delta = model.scalar("control.l_delta", ref.l_delta)
        l_v = _either(model.scalar("control.l_v", ref.l_v), arb(0))
        finite = chord is not None
        ok = bool(finite and l_v >= 0 and (l_delta is None or l_delta >= chord))
        absolute = -math.inf if not finite else (0.0 if l_delta is None
                                                 else lower(l_delta - chord))
    if finite:
        detail = (f"sup over slips and the box of the chord slope in {_ends(chord)} Pa/m; "
                  f"l_delta {'omitted: the tightest value' if l_delta is None else _ends(l_delta)}"
                  f", l_v {_ends(l_v)}")
    else:
        detail = ("no finite sector constant at some point of the box (a static drop, or a "
                  "backward onset not proved >= 0)")
    if finite and not ok:
        detail += "; not proved l_delta >= the supremum and l_v >= 0 at every point"
    return _check("A5_sector", ok, absolute,
                  _relative(absolute, nearest(chord) if finite else math.inf), "Pa/m",
                  _method(model, "sup over x1 > 0 of the chord slope per distinct element"),
                  detail, {"tightest_l_delta_enclosure": _ends(chord)})


def _gain_check(check_id: str, gain: arb, bound: arb | None, units: str, formula: str,
                model: BoxModel, why_none: str) -> Check:
    method = _method(model, f"the bound {formula}") + ("; lambda > bound is monotone in the "
                                                        "gain: decided at the gain's lower "
                                                        "end against the bound's upper end")
    if bound is None:
        return _check(check_id, False, -math.inf, -math.inf, units, method,
                      f"bound {formula} {why_none}", {"bound_enclosure": _ends(None)})
    with precision():
        ok = bool(gain > bound)
        absolute = lower(gain - bound)
    detail = (f"gain in {_ends(gain)} {'>' if ok else 'not proved >'} {formula} in "
              f"{_ends(bound)} {units} over the box")
    return _check(check_id, ok, absolute, _relative(absolute, nearest(bound) or nearest(gain)),
                  units, method, detail, {"bound_enclosure": _ends(bound)})


def check_cond1_lambda_delta(model: BoxModel) -> Check:
    """cond1_lambda_delta over the box: lambda_delta > (l_delta + w)/mu_min at every point."""
    ref = model.reference
    with precision():
        tight_mu, chord = _tightest(model)
        mu_min = _either(model.scalar("control.mu_min", ref.mu_min), tight_mu)
        l_delta = _either(model.scalar("control.l_delta", ref.l_delta), chord)
        w = model.scalar("control.storage_weight", ref.storage_weight)
        gain = model.scalar("control.lambda_delta", ref.lambda_delta)
        bound = None
        why = "is infinite: no finite l_delta exists at some point (A5)"
        if l_delta is not None:
            if mu_min > 0:
                bound = (l_delta + w) / mu_min
            else:
                why = "is undefined: mu_min is not proved positive over the box"
        return _gain_check("cond1_lambda_delta", gain, bound, "Pa/m", "(l_delta + w)/mu_min",
                           model, why)


def check_cond1_lambda_v(model: BoxModel) -> Check:
    """cond1_lambda_v over the box: lambda_v > l_v/mu_min at every point."""
    ref = model.reference
    with precision():
        tight_mu, _ = _tightest(model)
        mu_min = _either(model.scalar("control.mu_min", ref.mu_min), tight_mu)
        l_v = _either(model.scalar("control.l_v", ref.l_v), arb(0))
        gain = model.scalar("control.lambda_v", ref.lambda_v)
        bound = l_v / mu_min if mu_min > 0 else None
        return _gain_check("cond1_lambda_v", gain, bound, "Pa s/m", "l_v/mu_min", model,
                           "is undefined: mu_min is not proved positive over the box")


def check_integral_gain(model: BoxModel) -> Check:
    """theorem2_lambda_xi over the box: lambda_xi > 0 at every point (its lower end)."""
    gain = model.scalar("control.lambda_xi", model.reference.lambda_xi)
    with precision():
        ok = bool(gain > 0)
        absolute = lower(gain)
    return _check("theorem2_lambda_xi", ok, absolute, math.copysign(1.0, absolute) if absolute
                  else 0.0, "Pa/m", _method(model, "the gain's lower end against 0"),
                  f"lambda_xi in {_ends(gain)} Pa/m {'>' if ok else 'not proved >'} 0 over the "
                  f"box (Theorems 2 and 3 need lambda_xi > 0)", {"lambda_xi_enclosure":
                                                                  _ends(gain)})


def check_lemma1(model: BoxModel) -> Check:
    """lemma1_passivity_map over the box: inf over x1 > 0 of psi_i >= 0 at every point.

    The exact per-element reduction of the point check (``docs/certificates.md``) applies at
    every point of the box when its premises are proved over the box: lambda_delta,
    lambda_v >= 0, mu A >= 0 on the slips, F_s* >= 0 and C_p >= 0 entrywise (C_p does not vary;
    a C_p with negative entries is not handled over a box).
    """
    ref = model.reference
    law = type(ref.friction)
    with precision():
        lam_d = model.scalar("control.lambda_delta", ref.lambda_delta)
        lam_v = model.scalar("control.lambda_v", ref.lambda_v)
        w = model.scalar("control.storage_weight", ref.storage_weight)
        psi, premises = None, bool(lam_d >= 0 and lam_v >= 0
                                   and np.all(ref.relation_matrix >= 0))
        groups = model.friction_groups()
        for g in groups:
            c_ii = sum((point(v) * point(v) for v in g.extra), arb(0))
            value = psi_infimum(law, g, c_ii, lam_d, w).value
            psi = value if psi is None else psi.min(value)
            load = law.mu_static_enclosure(g.prm, g.delta0) * g.stress
            premises = premises and bool(load >= 0 and element_bounds(law, g)[0] >= 0)
        finite = bool(psi.is_finite())
        ok = bool(premises and finite and psi >= 0)
        absolute = lower(psi) if finite else -math.inf
    detail = (f"inf over slips, elements and the box of psi_i = e2^T y2 / (x3_i x1_i) in "
              f"{_ends(psi) if finite else '(unbounded below: a static drop)'} Pa/m")
    if not premises:
        detail += ("; the per-element reduction needs lambda_delta, lambda_v >= 0, mu A >= 0, "
                   "F_s* >= 0 and C_p >= 0 proved over the box: not proved, so it proves "
                   "nothing here")
    elif not ok:
        detail += "; not proved >= 0 at every point"
    scale = lower(lam_d) * float(np.min(ref.area))
    return _check("lemma1_passivity_map", ok, absolute, _relative(absolute, scale), "Pa/m",
                  _method(model, f"inf over x1 > 0 of psi_i on {len(groups)} distinct "
                          "elements (the exact per-element reduction of the point check)"),
                  detail, {"psi_min_enclosure": _ends(psi) if finite else [-math.inf,
                                                                           -math.inf]})
