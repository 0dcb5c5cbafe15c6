"""Passivity maps of the three design steps, evaluated on the true friction law.

States are arrays whose last axis runs over the n elements (leading axes are a batch):
x1 >= 0 the shifted slip (m), x3 the shifted slip rate (m/s), xi_e (q,) the integral error,
ptilde (q,) the pressure error of the actuator (Pa).  Forces are per unit fault area (Pa).

* Step 1, Lemma 1: e2^T y2 = -w x1^T |x3| + x3^T F(x1, x3, p) with p of eq. (p) and
  F = g - b C_p p of eq. (Coulomb2); w is the storage weight on x1 (``storage_weight``).
* Step 2, Theorem 2: xi_e^T C_p^T L(C_p xi_e), L = lambda_xi b C_p C_p^T sign(x3) C_p xi_e.
* Step 3, Theorem 3: the slack e1^T y1 - ptilde^T ptilde - dV_p/dt of the dissipation inequality,
  V_p = 1/2 ptilde^T C_h^{-1} ptilde, dptilde/dt = C_h (ptilde_inf - ptilde),
  ptilde_inf = -mu_min C_p^T |x3| (eq. pinf), e1^T y1 = -x3^T b C_p ptilde.

The Lemma-1 check reduces the condition exactly to one slip per element (see
:func:`lemma1_element_margin`) and proves inf over x1 > 0 of psi_i >= 0 with interval arithmetic
from the friction law's closed form (``FrictionLaw.margin_infimum``); its witnesses are proved
in interval arithmetic as well and re-evaluated on the full n-element map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from flint import arb
from numpy.typing import NDArray

from passivity_cert.checks.sector import (
    ElementGroup,
    FrictionBounds,
    element_groups,
    friction_bounds,
    mu_area,
    sector_chord,
    slip_scale,
)
from passivity_cert.model.friction import FrictionLaw
from passivity_cert.model.parameters import ParameterSet
from passivity_cert.results import Check, Margin, Status
from passivity_cert.verify.enclosure import (
    PRECISION,
    Infimum,
    lower,
    nearest,
    point,
    precision,
    upper,
)

__all__ = [
    "actuator_dissipation_slack",
    "check_integral_gain",
    "check_lemma1_passivity_map",
    "friction_term",
    "integral_map",
    "lemma1_element_margin",
    "lemma1_map",
    "lemma1_pressure",
    "psi_infimum",
]


def lemma1_pressure(params: ParameterSet, x1: NDArray[np.float64],
                    x3: NDArray[np.float64]) -> NDArray[np.float64]:
    """p = -lambda_delta C_p^T x1 - lambda_v C_p^T |x3| (eq. p), shape (..., q)."""
    return -(params.lambda_delta * x1 + params.lambda_v * np.abs(x3)) @ params.relation_matrix


def friction_term(params: ParameterSet, x1: NDArray[np.float64], x3: NDArray[np.float64],
                  p: NDArray[np.float64]) -> NDArray[np.float64]:
    """F(x1, x3, p) = g - b C_p p of eq. (Coulomb2) while slipping.

    g = sign(x3) mu(x1 + delta_0) A sigma' - F_s*, b = sign(x3) mu(x1 + delta_0) A.  At
    x3_i = 0 the sign is set-valued; this returns the selection sign(0) = 0, which is exact for
    every product x3_i F_i the passivity maps use.
    """
    mu_a = mu_area(params, x1)
    pressure = p @ params.relation_matrix.T
    return np.sign(x3) * mu_a * (params.normal_stress - pressure) - params.equilibrium_friction


def lemma1_map(params: ParameterSet, x1: NDArray[np.float64],
               x3: NDArray[np.float64]) -> NDArray[np.float64]:
    """e2^T y2 = -w x1^T |x3| + x3^T F(x1, x3, p(x1, x3)) of Lemma 1 (W/m^2 per unit area).

    Parameters
    ----------
    params : ParameterSet
        Gains lambda_delta, lambda_v of eq. (p), C_p, the friction law and w.
    x1, x3 : ndarray (..., n)
        Shifted slip (m, >= 0) and slip rate (m/s); leading axes are a batch.

    Returns
    -------
    ndarray (...)
        The passivity map, with F of eq. (Coulomb2) and sign(0) = 0 (exact for x3_i F_i).
    """
    force = friction_term(params, x1, x3, lemma1_pressure(params, x1, x3))
    return np.sum(-params.storage_weight * x1 * np.abs(x3) + x3 * force, axis=-1)


def integral_map(params: ParameterSet, x1: NDArray[np.float64], x3: NDArray[np.float64],
                 xi_e: NDArray[np.float64]) -> NDArray[np.float64]:
    """xi_e^T C_p^T L(C_p xi_e) of Theorem 2's proof, sign(0) = 0 where x3_i = 0."""
    c_p = params.relation_matrix
    sign = np.sign(x3)
    b = sign * mu_area(params, x1)
    z = sign * (xi_e @ c_p.T)
    out = params.lambda_xi * b * ((z @ c_p) @ c_p.T)
    return np.sum((xi_e @ c_p.T) * out, axis=-1)


def check_integral_gain(params: ParameterSet) -> Check:
    """theorem2_lambda_xi: lambda_xi > 0, the gain condition Theorems 2 and 3 add to (cond1).

    Exact (a binary64 number compared with 0).  With lambda_xi < 0 the witness is the state
    x1 = 0, x3 = 1 m/s on every element, xi_e = 1 per well, where Step 2's map
    ``integral_map`` is lambda_xi times a sum of nonnegative terms; with lambda_xi = 0 the
    integral action of eq. (pt) vanishes and no tracking of r3 != 0 is claimed.
    """
    gain = float(params.lambda_xi)
    ok = gain > 0.0
    method = "exact: the binary64 gain compared with 0"
    witness = None
    if ok:
        detail = f"lambda_xi = {gain:.6g} Pa/m > 0"
    elif gain == 0.0:
        detail = ("lambda_xi = 0: the integral action of eq. (pt) vanishes, so the tracking of "
                  "Theorems 2 and 3 (r3 != 0) does not hold; they need lambda_xi > 0")
        witness = {"lambda_xi": gain}
    else:
        x1, x3 = np.zeros(params.n), np.ones(params.n)
        xi_e = np.ones(params.relation_matrix.shape[1])
        value = float(integral_map(params, x1, x3, xi_e))
        detail = (f"lambda_xi = {gain:.6g} Pa/m < 0: Step 2's map xi_e^T C_p^T L(C_p xi_e) = "
                  f"{value:.6g} at x1 = 0, x3 = 1 m/s on every element, xi_e = 1 per well; "
                  f"Theorems 2 and 3 need lambda_xi > 0")
        witness = {"lambda_xi": gain, "x1": 0.0, "x3": 1.0, "xi_e": 1.0,
                   "integral_map": value}
    return Check(id="theorem2_lambda_xi", status=Status.PASS if ok else Status.FAIL,
                 margin=Margin(gain, float(np.sign(gain)), "Pa/m"), method=method,
                 detail=detail, witness=witness, values={"lambda_xi": gain})


def actuator_dissipation_slack(params: ParameterSet, x1: NDArray[np.float64],
                               x3: NDArray[np.float64], ptilde: NDArray[np.float64],
                               mu_min: float) -> NDArray[np.float64]:
    """e1^T y1 - ptilde^T ptilde - dV_p/dt of Theorem 3's proof (claimed >= 0).

    As printed (eq. pinf, implicit unit gain kappa = 1 Pa s/m); for any kappa the slack is
    |x3|^T (mu_min - mu A) C_p ptilde, see ``docs/certificates.md``.
    """
    c_p = params.relation_matrix
    ptilde_inf = -mu_min * (np.abs(x3) @ c_p)
    dv_p = np.sum(ptilde * (ptilde_inf - ptilde), axis=-1)
    b = np.sign(x3) * mu_area(params, x1)
    e1_y1 = -np.sum(x3 * b * (ptilde @ c_p.T), axis=-1)
    return e1_y1 - np.sum(ptilde * ptilde, axis=-1) - dv_p


def lemma1_element_margin(params: ParameterSet,
                          x1: NDArray[np.float64]) -> NDArray[np.float64]:
    """psi_i(x1) = c_ii lambda_delta mu(x1 + delta_0) A - w - chord_i(x1), in Pa/m.

    With only element i moving forward (x3 = s e_i, s > 0, x1 = x1 e_i),
    e2^T y2 = s x1 psi_i(x1) + s^2 c_ii lambda_v mu A, where c_ii = (C_p C_p^T)_ii and
    chord_i is :func:`passivity_cert.checks.sector.sector_chord`.  For nonnegative gains every cross
    term of e2^T y2 is nonnegative (C_p C_p^T >= 0, x1 >= 0), an element moving backward at
    rate s contributes its forward value plus 2 s F_s*_i >= 0, and s -> 0+ is the worst case
    (``docs/certificates.md``), so e2^T y2 >= 0 for all states
    iff psi_i(x1) >= 0 for every element i and every x1 > 0 (and no static drop at x1 = 0).
    ``x1`` has shape (..., n) (one slip per element) and x1 > 0.
    """
    c_ii = np.sum(params.relation_matrix**2, axis=1)
    mu_a = mu_area(params, x1)
    return (c_ii * params.lambda_delta * mu_a - params.storage_weight
            - sector_chord(params, x1))


def _outer_nonnegative(c_p: NDArray[np.float64]) -> bool:
    """C_p C_p^T >= 0 entrywise, exactly (immediate for C_p >= 0, else in rationals)."""
    if np.all(c_p >= 0):
        return True
    rows = [[Fraction(float(v)) for v in row] for row in c_p]
    return all(sum((a * b for a, b in zip(ri, rj, strict=True)), Fraction(0)) >= 0
               for i, ri in enumerate(rows) for rj in rows[i:])


@dataclass(frozen=True)
class _Element:
    """The enclosed reduction for one group of identical elements."""

    group: ElementGroup
    gain: arb            # c_ii lambda_delta A
    quad: arb            # c_ii lambda_v A
    psi: arb             # inf over x1 > 0 of psi_i (not finite with a static drop)
    at: float            # where (0.0: x1 -> 0+, inf: x1 -> inf, nan: anywhere)
    load: arb            # F_s*_i = mu_static(delta_0) A sigma' (the reduction needs >= 0)
    mu_low: arb          # inf over x1 >= 0 of mu A (the reduction needs >= 0)


def psi_infimum(law: FrictionLaw | type[FrictionLaw], g: ElementGroup, c_ii: arb,
                lambda_delta: arb, storage_weight: arb) -> Infimum:
    """inf over x1 > 0 of psi_i(x1) = c_ii lambda_delta mu A - w - chord_i(x1), enclosed.

    The law's ``margin_infimum`` with gain c_ii lambda_delta A and stress A sigma', minus w;
    not finite with a static drop.  Every argument may be a ball of a parameter box.
    """
    with precision():
        inf = law.margin_infimum(g.prm, g.delta0, c_ii * lambda_delta * g.area, g.stress)
        return Infimum(inf.value - storage_weight if inf.bounded else arb.neg_inf(), inf.at)


def _reduction(params: ParameterSet) -> tuple[list[_Element], NDArray[np.intp]]:
    """inf over x1 > 0 of psi_i, enclosed, for every distinct element."""
    law = params.friction
    groups, inverse = element_groups(params, extra=params.relation_matrix)
    lam_d, lam_v, w = point(params.lambda_delta), point(params.lambda_v), point(
        params.storage_weight)
    out = []
    with precision():
        for g in groups:
            c_ii = sum((point(v) * point(v) for v in g.extra), arb(0))
            inf = psi_infimum(law, g, c_ii, lam_d, w)
            load = law.mu_static_enclosure(g.prm, g.delta0) * g.stress
            mu_low = law.margin_infimum(g.prm, g.delta0, g.area, arb(0)).value
            out.append(_Element(g, c_ii * lam_d * g.area, c_ii * lam_v * g.area, inf.value,
                                inf.at, load, mu_low))
    return out, inverse


def _psi_ball(params: ParameterSet, e: _Element, x1: float) -> arb:
    """psi_i(x1) = gain mu(delta_0 + x1) - w - A sigma' drop(x1)/x1, enclosed (x1 > 0)."""
    law, g, slip = params.friction, e.group, point(x1)
    return (e.gain * law.mu_enclosure(g.prm, g.delta0 + slip) - point(params.storage_weight)
            - g.stress * law.drop_enclosure(g.prm, g.delta0, slip) / slip)


def _witness_slip(params: ParameterSet, e: _Element) -> float:
    """A slip where psi_i < 0 is proved: the law's minimiser, or the best of a 2^k ladder."""
    scale = max(slip_scale(params), 1e-300)
    if e.at > 0 and math.isfinite(e.at):
        ladder = [e.at]
    elif e.at == 0:
        ladder = [math.ldexp(scale, -k) for k in range(0, 1075, 4)]
    else:
        ladder = [math.ldexp(scale, k) for k in range(0, 1000, 4)]
    ladder = [x for x in ladder if 0 < x < math.inf]
    best = ladder[0]
    for x1 in ladder:
        psi = _psi_ball(params, e, x1)
        if psi < 0:
            return x1
        if nearest(psi) < nearest(_psi_ball(params, e, best)):
            best = x1
    return best


def _lemma1_witness(params: ParameterSet, e: _Element, i: int, x1_i: float, *,
                    backward: bool = False) -> dict[str, object]:
    """Full-state witness: only element i moves, at slip x1_i, with a small rate s.

    With phi = x1 psi_i(x1) < 0 (or the onset force at x1 = 0), e2^T y2 = s phi + s^2 quad
    mu A: s is small enough that the quadratic lambda_v term cannot compensate (large when
    lambda_v < 0).  ``violated`` is proved in interval arithmetic; ``e2_y2`` is the full map
    re-evaluated in floating point.
    """
    law, g = params.friction, e.group
    with precision():
        slip = point(x1_i)
        if x1_i > 0:
            phi = slip * _psi_ball(params, e, x1_i)
        else:
            sign = -1 if backward else 1
            phi = (sign * law.mu_enclosure(g.prm, g.delta0)
                   - law.mu_static_enclosure(g.prm, g.delta0)) * g.stress
        quad = e.quad * law.mu_enclosure(g.prm, g.delta0 + slip)
        q, f = nearest(quad), nearest(phi)
        if params.lambda_v < 0:            # large enough to beat s phi, if a float is
            s = min(2.0 * (abs(f) + 1.0) / (-q), 1e150) if q < 0 else 1.0
        else:
            s = 1e-3 if not q > 0 or not f < 0 else min(1e-3, 0.5 * -f / q)
        rate = point(s)
        ball = rate * phi + rate * rate * quad
        violated = bool(ball < 0)
    x1 = np.zeros(params.n)
    x3 = np.zeros(params.n)
    x1[i], x3[i] = x1_i, -s if backward else s
    return {"element": i, "x1": x1_i, "x3": float(x3[i]),
            "e2_y2": float(lemma1_map(params, x1, x3)), "e2_y2_enclosure": [lower(ball),
                                                                           upper(ball)],
            "violated": violated, "other_elements": "x1 = x3 = 0"}


def _sampled_full_states(params: ParameterSet, rng: np.random.Generator,
                         count: int = 256) -> tuple[float, dict[str, object] | None]:
    """Smallest e2^T y2 / (|x3|^T x1 + |x3|^T |x3|) over random states of the full system.

    An independent cross-check of the per-element reduction (negative only if the reduction
    is wrong or does not apply); e2^T y2 is credited with 1e-9 of the size of its terms (its
    rounding).  States: x1 in [0, 4 slip scales]^n, x3 in [-1, 1]^n m/s, sparse.  Returns the
    minimum and, when it is negative, the full state as a witness (e2^T y2 re-evaluated).
    """
    n = params.n
    reach = 4.0 * slip_scale(params)
    mask = rng.random((count, n)) < rng.random((count, 1))
    x1 = reach * rng.random((count, n)) * mask
    x3 = (2.0 * rng.random((count, n)) - 1.0) * mask
    norm = np.sum(np.abs(x3) * (x1 + np.abs(x3)), axis=1)
    keep = norm > 0
    x1, x3 = x1[keep], x3[keep]
    force = friction_term(params, x1, x3, lemma1_pressure(params, x1, x3))
    rounding = 1e-9 * np.sum(np.abs(x3) * (np.abs(force) + 2 * params.equilibrium_friction
                                           + params.storage_weight * x1), axis=1)
    values = (lemma1_map(params, x1, x3) + rounding) / norm[keep]
    if not values.size:
        return np.inf, None
    k = int(np.argmin(values))
    if values[k] >= 0:
        return float(values[k]), None
    value = float(lemma1_map(params, x1[k], x3[k]))
    return float(values[k]), {"x1": x1[k].tolist(), "x3": x3[k].tolist(), "e2_y2": value,
                              "violated": bool(value < 0), "found_by": "random full state"}


def check_lemma1_passivity_map(params: ParameterSet, bounds: FrictionBounds | None = None,
                               *, seed: int = 0) -> Check:
    """lemma1_passivity_map: e2^T y2 >= 0 for the true friction and the gains of eq. (p).

    Method: the exact per-element reduction of :func:`lemma1_element_margin` (valid for
    lambda_delta, lambda_v >= 0, A > 0, C_p C_p^T >= 0 entrywise, sigma' >= 0), and a proof
    that inf over x1 > 0 of psi_i >= 0 for every element from an interval enclosure of the
    infimum (``FrictionLaw.margin_infimum``, which states its case analysis); the backward
    onset (mu + mu_static) A sigma' >= 0 is proved the same way.  A random sample of full
    states is a cross-check.  A failure carries a witness state whose violation is proved in
    interval arithmetic (``violated``) and re-evaluated on the full map.

    Parameters
    ----------
    params : ParameterSet
    bounds : FrictionBounds or None
        Precomputed :func:`passivity_cert.checks.sector.friction_bounds` (None: computed here).
    seed : int
        Seed of the random full-state cross-check (deterministic by default).

    Returns
    -------
    Check
        Margin: min over elements and slips of psi_i (Pa/m, nearest float of its enclosure),
        relative to c_ii lambda_delta mu A there; witness on failure: a state (x1, x3).
    """
    b = friction_bounds(params) if bounds is None else bounds
    elements, inverse = _reduction(params)
    psi_group = np.array([nearest(e.psi) if e.psi.is_finite() else -np.inf for e in elements])
    psi_each = psi_group[inverse]
    i = int(np.argmin(psi_each))
    worst = elements[inverse[i]]
    with precision():
        proved = all(e.psi >= 0 for e in elements)
        psi_min = worst.psi
        for e in elements:
            psi_min = psi_min.min(e.psi)
        onset = [e for e in elements if not e.psi.is_finite() or not e.load >= 0]
        gains_ok = (params.lambda_delta >= 0 and params.lambda_v >= 0
                    and bool(np.all(params.area > 0)) and all(e.mu_low >= 0 for e in elements)
                    and _outer_nonnegative(params.relation_matrix))
    sampled, sampled_witness = _sampled_full_states(params, np.random.default_rng(seed))
    x_min = worst.at if math.isfinite(worst.at) else slip_scale(params)
    values = {"worst_element": i, "worst_slip": x_min, "psi_min": float(psi_each[i]),
              "psi_min_enclosure": [lower(psi_min), upper(psi_min)],
              "sampled_min_normalised": sampled, "onset_min": float(np.min(b.onset_backward)),
              "distinct_elements": len(elements)}
    witness = None
    if onset:
        e = onset[0]
        backward = e.psi.is_finite()
        j = e.group.first
        witness = _lemma1_witness(params, e, j, 0.0, backward=backward)
        absolute, relative = -np.inf, -np.inf
        cause = "negative effective normal stress" if backward else "static friction drop"
        detail = (f"{cause} at element {j}: e2^T y2 < 0 for a small "
                  f"{'backward' if backward else 'forward'} slip rate at x1 = 0, whatever the "
                  f"gains")
    else:
        mu_a = float(mu_area(params, x_min)[i])
        c_ii = float(np.sum(params.relation_matrix[i] ** 2))
        absolute = float(psi_each[i])
        scale = c_ii * abs(params.lambda_delta) * mu_a
        relative = absolute / scale if scale > 0 else (-np.inf if absolute < 0 else 0.0)
        change = (f"lambda_delta could shrink by {relative:.3g} of itself there" if relative >= 0
                  else f"lambda_delta is short by {-relative:.3g} of itself there")
        where = ("x1 -> 0+" if worst.at == 0 else "x1 -> inf" if worst.at == math.inf
                 else f"x1 = {x_min:.6g} m")
        detail = (f"inf over slips of e2^T y2 / (x3_i x1_i) = {absolute:.6g} Pa/m at element "
                  f"{i}, {where}, enclosure [{lower(psi_min):.6g}, {upper(psi_min):.6g}] "
                  f"({change})")
        if not proved or not gains_ok:
            with precision():
                witness = _lemma1_witness(params, worst, i, _witness_slip(params, worst))
            if not proved and not witness["violated"]:
                detail += "; not proved >= 0 (the enclosure contains 0)"
        elif sampled_witness is not None:
            witness = sampled_witness
            detail += "; a random full state breaks e2^T y2 >= 0"
    if not gains_ok:
        detail += ("; the per-element reduction needs lambda_delta, lambda_v >= 0, A > 0, "
                   "mu A >= 0 and C_p C_p^T >= 0 entrywise, so it proves nothing here")
        if sampled_witness is not None:
            witness = sampled_witness
    ok = witness is None and gains_ok and proved
    return Check(
        id="lemma1_passivity_map", status=Status.PASS if ok else Status.FAIL,
        margin=Margin(absolute, relative, "Pa/m"),
        method=(f"exact per-element reduction; inf over x1 > 0 of psi_i proved >= 0 on "
                f"{len(elements)} distinct elements in interval arithmetic (python-flint arb, "
                f"{PRECISION} bits): {params.friction.reduction}; 256 random full states as "
                f"a cross-check"),
        detail=detail, witness=witness, values=values,
    )
