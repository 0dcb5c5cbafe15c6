"""Friction bounds of assumptions A4 and A5 and the gain bounds of eq. (cond1).

All quantities are per element (the friction term g of eq. (Coulomb2) is diagonal), forces per
unit fault area (Pa), slips in m, velocities in m/s.

Tightest constants, enclosed in interval arithmetic (:mod:`passivity_cert.verify.enclosure`) from
each
law's closed form (``FrictionLaw.margin_infimum``):

* ``mu_min`` (A4): inf over x1 >= 0 of mu(x1 + delta_0) A.
* ``l_delta`` (A5, eq. gsector): for x3_i < 0 the product x3_i g_i = |x3_i| (mu A sigma' + F_s*_i)
  is nonnegative, and for x3_i > 0 it is x3_i (mu(x1+delta_0) - mu_static(delta_0)) A sigma'.
  Letting x3_i -> 0+ shows that (gsector) holds iff l_v >= 0 and
  l_delta >= sup_{x1 > 0} (mu_static(delta_0) - mu(delta_0 + x1)) A sigma' / x1 (a chord slope).
  A static drop (mu_static > mu at delta_0) makes the chord unbounded near x1 = 0: no finite
  constants exist.
* ``l_v``: the tightest value is 0 (it never helps near x3 = 0).

A verdict passes only when the enclosure proves it, so a declared constant equal to the
floating-point value of a closed form passes or fails on the side of the exact value.  The
floating-point helpers below (``mu_area``, ``sector_chord``, ...) evaluate the maps at states,
for witnesses and tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from flint import arb
from numpy.typing import NDArray

from passivity_cert.model.friction import FrictionLaw, LinearSlipWeakening, SlipWeakening
from passivity_cert.model.parameters import ParameterSet
from passivity_cert.report import format_number
from passivity_cert.results import Check, Margin, Status
from passivity_cert.verify.enclosure import PRECISION, lower, nearest, point, precision, upper

__all__ = [
    "ElementGroup",
    "FrictionBounds",
    "check_cond1_lambda_delta",
    "check_cond1_lambda_v",
    "check_mu_min",
    "check_sector",
    "coefficient_drop",
    "element_bounds",
    "element_groups",
    "friction_bounds",
    "mu_area",
    "onset_friction",
    "sector_chord",
    "sector_lhs_rhs",
    "slip_scale",
]


@dataclass(frozen=True)
class ElementGroup:
    """Elements with identical friction inputs: one interval evaluation serves them all.

    ``prm`` are the law's parameters (``FrictionLaw.margin_infimum``), ``delta0``, ``area``
    and ``stress`` (A sigma') exact balls, ``extra`` the caller's extra columns of the group.
    """

    first: int
    prm: dict[str, arb]
    delta0: arb
    area: arb
    stress: arb
    extra: tuple[float, ...]


def _unique_rows(table: NDArray[np.float64]
                 ) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.intp]]:
    """``np.unique(table, axis=0, return_index=True, return_inverse=True)`` for a float table:
    the distinct rows in lexicographic order, the first row of each, the row of each row.

    A stable lexicographic sort of the columns and a comparison of neighbours, without
    ``np.unique``'s structured-dtype view, whose comparison turns any exception raised inside
    it (a RecursionError near Python's limit, an interrupt) into a misleading TypeError."""
    table = np.asarray(table, dtype=float)
    n = table.shape[0]
    if n == 0:
        return table[:0], np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    order = np.lexsort(table.T[::-1]) if table.shape[1] else np.arange(n)
    ordered = table[order]
    new = np.ones(n, dtype=bool)
    new[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    group = np.cumsum(new) - 1
    inverse = np.empty(n, dtype=np.intp)
    inverse[order] = group
    return ordered[new], order[new].astype(np.intp), inverse


def element_groups(params: ParameterSet, extra: NDArray[np.float64] | None = None,
                   ) -> tuple[list[ElementGroup], NDArray[np.intp]]:
    """Group the elements by their friction inputs (law parameters, delta_0, A, sigma').

    Parameters
    ----------
    params : ParameterSet
    extra : ndarray (n, k) or None
        Further per-element columns that must agree within a group (e.g. rows of C_p).

    Returns
    -------
    groups : list of ElementGroup
        One per distinct row (O(n log n) to find; the default fault has 10).
    inverse : ndarray (n,)
        The group of each element.
    """
    n = params.n
    columns = params.friction.parameter_columns(n)
    names = list(columns)
    parts = [*columns.values(), params.initial_slip, params.area, params.normal_stress]
    table = np.column_stack([np.broadcast_to(c, (n,)) for c in parts])
    if extra is not None:
        table = np.column_stack([table, extra])
    rows, first, inverse = _unique_rows(table)
    k = len(names)
    groups = []
    with precision():                       # A sigma' is a product: at the working precision
        for row, i in zip(rows, first, strict=True):
            area = point(row[k + 1])
            groups.append(ElementGroup(
                first=int(i),
                prm={name: point(v) for name, v in zip(names, row[:k], strict=True)},
                delta0=point(row[k]), area=area, stress=area * point(row[k + 2]),
                extra=tuple(float(v) for v in row[k + 3:])))
    return groups, inverse.reshape(-1)


@dataclass(frozen=True)
class FrictionBounds:
    """Tightest constants of A4/A5 for one parameter set, enclosed, and the ones cond1 uses.

    Per element (floats nearest the enclosures, for reports): ``mu_inf`` (inf of mu A over
    slips) and ``chord_sup`` (sup of the chord slope of eq. gsector, Pa/m; inf with a static
    drop).  ``*_ball`` are the arb enclosures that decide the verdicts; ``tight_l_delta_ball``
    is None when no finite constant exists.  ``mu_min``, ``l_delta``, ``l_v`` (and their balls)
    are the values the (cond1) checks use: declared where given, else tightest.
    """

    mu_inf: NDArray[np.float64]
    chord_sup: NDArray[np.float64]
    onset_backward: NDArray[np.float64]
    tight_mu_min: float
    tight_l_delta: float
    tight_l_v: float
    mu_min: float
    l_delta: float
    l_v: float
    tight_mu_min_ball: arb
    tight_l_delta_ball: arb | None
    mu_min_ball: arb
    l_delta_ball: arb | None
    l_v_ball: arb
    method: str


def slip_scale(params: ParameterSet) -> float:
    """A characteristic slip (m): the largest d_c of the law, else d_max, else 1 m."""
    d_c = getattr(params.friction, "d_c", None)
    if d_c is not None:
        return float(np.max(d_c))
    return float(params.d_max) if params.d_max > 0 else 1.0


def mu_area(params: ParameterSet, x1: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """mu(x1 + delta_0) A per element; a scalar ``x1`` is the same slip for every element."""
    slip = np.broadcast_to(np.asarray(x1, dtype=float), np.broadcast_shapes(
        np.shape(x1), params.initial_slip.shape)) + params.initial_slip
    return params.friction.mu(slip) * params.area


def coefficient_drop(law: FrictionLaw, delta0: NDArray[np.float64],
                     x1: NDArray[np.float64]) -> NDArray[np.float64]:
    """mu_static(delta_0) - mu(delta_0 + x1) in floating point, without cancellation.

    (A plain subtraction loses all digits when x1 is tiny against d_c; the closed forms use
    expm1 and differences of slips instead.)
    """
    x1 = np.asarray(x1, dtype=float)
    if isinstance(law, SlipWeakening):
        return law.dmu * np.exp(-delta0 / law.d_c) * np.expm1(-x1 / law.d_c)
    if isinstance(law, LinearSlipWeakening):
        travelled = np.minimum(delta0 + x1, law.d_c) - np.minimum(delta0, law.d_c)
        return (np.asarray(law.mu_s) - law.mu_d) * travelled / law.d_c
    return law.mu_static(delta0) - law.mu(delta0 + x1)


def sector_chord(params: ParameterSet, x1: NDArray[np.float64]) -> NDArray[np.float64]:
    """(mu_static(delta_0) - mu(delta_0 + x1)) A sigma' / x1: the slope l_delta must dominate.

    ``x1`` broadcasts against the elements (shape (..., n)); x1 > 0.
    """
    drop = coefficient_drop(params.friction, params.initial_slip, x1)
    return drop * params.area * params.normal_stress / x1


def onset_friction(params: ParameterSet) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """x3_i g_i / |x3_i| at x1 = 0 as x3_i -> 0+ and as x3_i -> 0-, per element (floats).

    Forward: (mu(delta_0) - mu_static(delta_0)) A sigma' (negative with a static drop);
    backward: (mu(delta_0) + mu_static(delta_0)) A sigma' (negative only for sigma' < 0).
    Where either is negative, no finite sector constants exist.
    """
    law, delta0 = params.friction, params.initial_slip
    scale = params.area * params.normal_stress
    mu, mu_s = law.mu(delta0), law.mu_static(delta0)
    return (mu - mu_s) * scale, (mu + mu_s) * scale


def element_bounds(law: FrictionLaw | type[FrictionLaw], g: ElementGroup,
                   ) -> tuple[arb, arb, arb]:
    """A4/A5 bounds of one group of elements, enclosed (its balls may be parameter boxes).

    Returns
    -------
    mu_inf : arb
        inf over x1 >= 0 of mu(delta_0 + x1) A (A4).
    chord_sup : arb
        sup over x1 > 0 of the chord slope of eq. (gsector) (A5); an infinite ball when no
        finite bound exists (static drop, or a backward onset not proved >= 0).
    backward : arb
        The backward onset (mu(delta_0) + mu_static(delta_0)) A sigma'.
    """
    with precision():
        mu_inf = law.margin_infimum(g.prm, g.delta0, g.area, arb(0)).value
        slope = law.margin_infimum(g.prm, g.delta0, arb(0), g.stress)
        backward = (law.mu_enclosure(g.prm, g.delta0)
                    + law.mu_static_enclosure(g.prm, g.delta0)) * g.stress
        chord = -slope.value if slope.bounded and backward >= 0 else arb.pos_inf()
    return mu_inf, chord, backward


def _expand(values: tuple[arb, ...], inverse: NDArray[np.intp], default: float) -> NDArray:
    """Per-element floats nearest the group balls (``default`` for an unbounded ball)."""
    near = np.array([nearest(v) if v.is_finite() else default for v in values])
    return near[inverse]


def friction_bounds(params: ParameterSet) -> FrictionBounds:
    """Tightest A4/A5 constants, enclosed, and the constants (declared or tightest) cond1 uses.

    Parameters
    ----------
    params : ParameterSet
        The parameter set; its friction law, delta_0, A and sigma' are used.

    Returns
    -------
    FrictionBounds
        Per element: inf of mu A (A4) and sup of the chord slope of eq. (gsector) (A5, inf
        with a static drop or sigma' < 0); overall: the tightest mu_min, l_delta, l_v = 0, and
        the values the (cond1) checks use (declared where given), with their enclosures.
    """
    law = params.friction
    groups, inverse = element_groups(params)
    with precision():
        mu_inf, chord, backward = zip(*(element_bounds(law, g) for g in groups), strict=True)
        tight_mu = mu_inf[0]
        for value in mu_inf[1:]:
            tight_mu = tight_mu.min(value)
        finite = all(c.is_finite() for c in chord)
        tight_l = None
        if finite:
            tight_l = chord[0]
            for value in chord[1:]:
                tight_l = tight_l.max(value)
    mu_min_ball = tight_mu if params.mu_min is None else point(params.mu_min)
    l_delta_ball = tight_l if params.l_delta is None else point(params.l_delta)
    tight_l_delta = nearest(tight_l) if tight_l is not None else math.inf
    return FrictionBounds(
        mu_inf=_expand(mu_inf, inverse, -math.inf), chord_sup=_expand(chord, inverse, math.inf),
        onset_backward=_expand(backward, inverse, -math.inf),
        tight_mu_min=nearest(tight_mu), tight_l_delta=tight_l_delta, tight_l_v=0.0,
        mu_min=nearest(mu_min_ball),
        l_delta=tight_l_delta if params.l_delta is None else params.l_delta,
        l_v=0.0 if params.l_v is None else params.l_v,
        tight_mu_min_ball=tight_mu, tight_l_delta_ball=tight_l,
        mu_min_ball=mu_min_ball, l_delta_ball=l_delta_ball,
        l_v_ball=arb(0) if params.l_v is None else point(params.l_v),
        method=(f"enclosed in interval arithmetic (python-flint arb, {PRECISION} bits) from "
                f"the closed form of {type(law).__name__}: {law.reduction}"),
    )


def sector_lhs_rhs(params: ParameterSet, x1: NDArray[np.float64], x3: NDArray[np.float64],
                   l_delta: float, l_v: float) -> tuple[float, float]:
    """Both sides of eq. (gsector) at one state: x3^T g and -l_delta |x3|^T x1 - l_v x3^T x3.

    g = sign(x3) mu(x1 + delta_0) A sigma' - F_s* (eq. Coulomb2 at p = 0, sign(0) = 0: the
    product x3_i g_i vanishes at x3_i = 0 whatever the selection of the set-valued sign).
    Floating point; the checks' witnesses are verified by :func:`_sector_sides_ball`.
    """
    g = np.sign(x3) * mu_area(params, x1) * params.normal_stress - params.equilibrium_friction
    lhs = float(x3 @ g)
    rhs = float(-l_delta * (np.abs(x3) @ x1) - l_v * (x3 @ x3))
    return lhs, rhs


def _sector_sides_ball(law: FrictionLaw, g: ElementGroup, x1: float, x3: float,
                       l_delta: arb, l_v: arb) -> tuple[arb, arb]:
    """Both sides of eq. (gsector) for a state nonzero on one element only, enclosed."""
    slip, rate = point(x1), point(x3)
    if x3 > 0 and x1 > 0:
        force = -law.drop_enclosure(g.prm, g.delta0, slip) * g.stress
    else:
        sign = 1 if x3 > 0 else -1
        force = (sign * law.mu_enclosure(g.prm, g.delta0 + slip)
                 - law.mu_static_enclosure(g.prm, g.delta0)) * g.stress
    return rate * force, -l_delta * abs(rate) * slip - l_v * rate * rate


def _relative(absolute: float, bound: float, value: float) -> float:
    """Margin divided by the size of the bound (by the value itself when the bound is 0)."""
    size = abs(bound) if bound != 0 else abs(value)
    if size == 0 or not np.isfinite(size):
        return 0.0 if absolute == 0 else float(np.sign(absolute)) * (np.inf if size == 0 else 0.0)
    return absolute / size


def _ends(ball: arb | None) -> list[float]:
    """[lower, upper] of a ball as floats rounded outwards (None: unbounded)."""
    return [math.inf, math.inf] if ball is None else [lower(ball), upper(ball)]


def check_mu_min(params: ParameterSet, bounds: FrictionBounds | None = None) -> Check:
    """A4_mu_min: the declared mu_min is a positive lower bound of mu(x1 + delta_0) A."""
    b = friction_bounds(params) if bounds is None else bounds
    i = int(np.argmin(b.mu_inf))
    declared = params.mu_min is not None
    value = b.mu_min
    with precision():
        positive = b.mu_min_ball > 0
        ok = positive and (not declared or b.mu_min_ball <= b.tight_mu_min_ball)
        absolute = nearest(b.tight_mu_min_ball - b.mu_min_ball) if declared else b.tight_mu_min
    source = "declared" if declared else "omitted; using the tightest value"
    detail = (f"mu_min = {format_number(value, 6)} ({source}); inf of mu A over slips = "
              f"{format_number(b.tight_mu_min, 17)} at element {i} "
              f"(enclosure {_ends(b.tight_mu_min_ball)})")
    witness = None
    if not ok:
        witness = {"element": i, "inf_mu_area": float(b.mu_inf[i]), "declared_mu_min": value}
        detail += ("; A4 needs mu_min > 0" if not positive else
                   "; the declared value is not proved <= the infimum")
    return Check(
        id="A4_mu_min", status=Status.PASS if ok else Status.FAIL,
        margin=Margin(absolute if value > 0 else min(absolute, value),
                      _relative(absolute, b.tight_mu_min, value), "mu A (A per unit area)"),
        method=b.method, detail=detail, witness=witness,
        values={"mu_min": value, "tightest_mu_min": b.tight_mu_min, "declared": declared,
                "argmin_element": i, "tightest_mu_min_enclosure": _ends(b.tight_mu_min_ball)},
    )


def check_sector(params: ParameterSet, bounds: FrictionBounds | None = None) -> Check:
    """A5_sector: eq. (gsector) holds for the declared (or tightest) l_delta, l_v."""
    b = friction_bounds(params) if bounds is None else bounds
    declared = params.l_delta is not None or params.l_v is not None
    l_delta, l_v = b.l_delta, b.l_v
    i = int(np.argmax(b.chord_sup))
    finite = b.tight_l_delta_ball is not None
    with precision():
        ok = (finite and b.l_v_ball >= 0
              and (params.l_delta is None or b.l_delta_ball >= b.tight_l_delta_ball))
        absolute = nearest(b.l_delta_ball - b.tight_l_delta_ball) if finite else -math.inf
    values = {"l_delta": l_delta, "l_v": l_v, "tightest_l_delta": b.tight_l_delta,
              "tightest_l_v": b.tight_l_v, "declared": declared, "argmax_element": i,
              "tightest_l_delta_enclosure": _ends(b.tight_l_delta_ball)}
    source = "declared" if declared else "omitted; using the tightest values"
    if finite:
        detail = (f"l_delta = {format_number(l_delta, 6)} Pa/m, l_v = {format_number(l_v, 6)} "
                  f"Pa s/m ({source}); tightest l_delta = {format_number(b.tight_l_delta, 17)} "
                  f"Pa/m at element {i} (enclosure {_ends(b.tight_l_delta_ball)}), "
                  f"tightest l_v = 0")
    elif b.onset_backward[i] < 0:
        detail = (f"negative effective normal stress at element {i}: x3 g < 0 at x1 = 0 for "
                  f"every small x3 < 0, so no finite l_delta, l_v satisfy (gsector)")
    else:
        detail = (f"static friction drop at element {i}: x3 g < 0 at x1 = 0 for every small "
                  f"x3 > 0, so no finite l_delta, l_v satisfy (gsector)")
    witness = None if ok else _sector_witness(params, b, i)
    return Check(
        id="A5_sector", status=Status.PASS if ok else Status.FAIL,
        margin=Margin(absolute if l_v >= 0 else min(absolute, l_v),
                      _relative(absolute, b.tight_l_delta, l_delta), "Pa/m"),
        method=b.method + "; per-element (g is diagonal), reduced to x3 -> 0+",
        detail=detail, witness=witness, values=values,
    )


def _sector_witness(params: ParameterSet, b: FrictionBounds, i: int) -> dict[str, object]:
    """A state (x1, x3), nonzero only at element i, where eq. (gsector) fails.

    ``violated`` is proved in interval arithmetic; ``x3_g`` and ``sector_rhs`` are the two
    sides (nearest floats of their enclosures).
    """
    law = params.friction
    l_delta = b.l_delta_ball if b.l_delta_ball is not None else arb(0)
    groups, inverse = element_groups(params)
    with precision():
        if b.l_v < 0:
            # x3 -> infinity at x1 = 0: the l_v x3^2 term grows faster than x3 g.
            i = 0
            g = groups[inverse[i]]
            gap = (law.mu_enclosure(g.prm, g.delta0)
                   - law.mu_static_enclosure(g.prm, g.delta0)) * g.stress
            x1_i, x3_i = 0.0, min(2.0 * (abs(nearest(gap)) + 1.0) / (-b.l_v), 1e150)
        elif b.tight_l_delta_ball is None:
            g = groups[inverse[i]]
            x1_i = 0.0
            forward, backward = onset_friction(params)
            onset = float(min(forward[i], backward[i]))
            x3_i = min(1e-6, 0.5 * -onset / b.l_v) if b.l_v > 0 else 1e-6
            if backward[i] < 0:
                x3_i = -x3_i
        else:
            g = groups[inverse[i]]
            x1_i, gap = _violating_slip(law, g, l_delta, slip_scale(params))
            x3_i = min(1.0, 0.5 * gap / b.l_v) if b.l_v > 0 else 1.0
        lhs, rhs = _sector_sides_ball(law, g, x1_i, x3_i, l_delta, b.l_v_ball)
        violated = bool(lhs < rhs)
    return {"element": i, "x1": x1_i, "x3": x3_i, "x3_g": nearest(lhs),
            "sector_rhs": nearest(rhs), "violated": violated, "other_elements": "x1 = x3 = 0"}


def _violating_slip(law: FrictionLaw, g: ElementGroup, l_delta: arb,
                    scale: float) -> tuple[float, float]:
    """A slip x1 > 0 where the chord slope exceeds l_delta, and the gap (chord - l_delta) x1.

    The largest of x1 = scale 2^-k (k = 0, 1, ..., 1074) where the gap is proved positive,
    else the one with the largest estimated gap (then the witness says not violated).
    """
    best = (scale, -math.inf)
    for k in range(1075):
        x1 = math.ldexp(scale, -k)
        if x1 == 0:
            break
        gap = law.drop_enclosure(g.prm, g.delta0, point(x1)) * g.stress - l_delta * x1
        if gap > 0:
            return x1, nearest(gap)
        if nearest(gap) > best[1]:
            best = (x1, nearest(gap))
    return best


def _gain_check(check_id: str, gain: float, bound: arb | None, mu_min: arb, units: str,
                formula: str, values: dict[str, object]) -> Check:
    method = (f"closed form (cond1), strict inequality proved against the enclosure of the "
              f"bound (python-flint arb, {PRECISION} bits)")
    if not mu_min > 0:
        return Check(id=check_id, status=Status.FAIL, margin=Margin(-np.inf, -np.inf, units),
                     method=method,
                     detail=f"bound {formula} undefined: mu_min = "
                            f"{format_number(nearest(mu_min), 6)} is not proved positive",
                     witness={"mu_min": nearest(mu_min)},
                     values=values)
    if bound is None:
        return Check(id=check_id, status=Status.FAIL, margin=Margin(-np.inf, -np.inf, units),
                     method=method, detail=f"bound {formula} is infinite: no finite l_delta "
                                           f"exists (A5)", witness={"gain": gain, "bound": np.inf},
                     values={**values, "bound": np.inf})
    ok = point(gain) > bound
    below = point(gain) <= bound
    absolute = nearest(point(gain) - bound)
    near = nearest(bound)
    relation = ">" if ok else ("<=" if below else "within the enclosure of")
    return Check(
        id=check_id, status=Status.PASS if ok else Status.FAIL,
        margin=Margin(absolute, _relative(absolute, near, gain), units),
        method=method,
        detail=(f"gain {format_number(gain, 17)} {relation} {formula} = "
                f"{format_number(near, 17)} {units}"),
        witness=None if ok else {"gain": gain, "bound": near},
        values={**values, "bound": near, "bound_enclosure": _ends(bound)},
    )


def check_cond1_lambda_delta(params: ParameterSet, bounds: FrictionBounds | None = None) -> Check:
    """cond1_lambda_delta: lambda_delta > (l_delta + w) / mu_min, w = storage_weight (Pa/m)."""
    b = friction_bounds(params) if bounds is None else bounds
    w = params.storage_weight
    with precision():
        bound = (None if b.l_delta_ball is None or not b.mu_min_ball > 0
                 else (b.l_delta_ball + point(w)) / b.mu_min_ball)
        return _gain_check("cond1_lambda_delta", params.lambda_delta, bound, b.mu_min_ball,
                           "Pa/m", "(l_delta + w)/mu_min",
                           {"l_delta": b.l_delta, "storage_weight": w, "mu_min": b.mu_min})


def check_cond1_lambda_v(params: ParameterSet, bounds: FrictionBounds | None = None) -> Check:
    """cond1_lambda_v: lambda_v > l_v / mu_min (Pa s/m)."""
    b = friction_bounds(params) if bounds is None else bounds
    with precision():
        bound = b.l_v_ball / b.mu_min_ball if b.mu_min_ball > 0 else None
        return _gain_check("cond1_lambda_v", params.lambda_v, bound, b.mu_min_ball, "Pa s/m",
                           "l_v/mu_min", {"l_v": b.l_v, "mu_min": b.mu_min})
