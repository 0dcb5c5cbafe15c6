"""The observer checks over a parameter box: one-parameter affine families and vertex arguments.

* The sliding observer (``observer_sliding_detectable``, ``observer_sliding_hurwitz``) depends on
  the box only through the onset weakening W0 = diag(mu'(delta_0) A sigma').  For the keys a box
  may span, W0 over the box is kappa W0(v) for one vertex v and a scalar kappa in a ball
  (proved: the law's onset slope mu'(delta_0) is the same for every element, sigma' scales
  uniformly), and the sliding error matrix B(W) is affine in W.  So:

  - Hurwitz for every uniform slip: the family s kappa W0(v), s in [0, 1], over the box is
    s' W0(v) for s' in [0, max kappa]: the vertex's own family widened
    (:func:`passivity_cert.checks.sliding_observer.check_observer_sliding_hurwitz` with
    ``weakening_scale``: anchored common-Lyapunov sub-intervals, Rump-verified at both ends).
  - Detectable at the onset for every point: one output injection L (stabilising at the largest
    kappa) with ``B(kappa W0(v)) - L C`` certified Hurwitz for every kappa of the box by the same
    covering (affine in kappa); detectability of every (C, B) in the family follows.

* ``observer_hurwitz`` and ``observer_friction_well_posed`` depend only on observer.epsilon.
  With L1 = 0 the error-energy certificate needs sym(D) > 0 for D = H0^or + M0 lambda2 L2 C_m,
  affine in lambda2 = 1/epsilon^2, and the well-posedness check needs the symmetric parts of
  K0^or (I - lambda1 L1 C_m) and D positive definite, affine in lambda1 and lambda2: positive
  definite at both ends of the interval, positive definite in between (a convex cone).  A~ with
  L1 != 0 depends on lambda1 and lambda2 = lambda1^2, not affinely on one parameter: no box
  method, the check fails as not provable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from flint import arb

from passivity_cert.box.keys import BoxModel
from passivity_cert.certify import certify
from passivity_cert.checks.observer import certify_dissipation, output_matrix
from passivity_cert.checks.overflow import all_finite, overflow_failure
from passivity_cert.checks.sector import element_groups
from passivity_cert.checks.sliding_observer import (
    DETECTABLE_ID,
    HURWITZ_ID,
    WELL_POSED_ID,
    certify_segment,
    check_observer_sliding_hurwitz,
    sliding_error_enclosure,
    sliding_error_overflow,
    stabilizing_injection,
)
from passivity_cert.model.friction import (
    Coulomb,
    FrictionLaw,
    LinearSlipWeakening,
    SlipWeakening,
    StaticKinetic,
)
from passivity_cert.model.parameters import LAW_KEYS, ParameterSet
from passivity_cert.results import Check, Margin, Status
from passivity_cert.verify.decay import balance_matrix
from passivity_cert.verify.enclosure import lower, nearest, point, precision, upper
from passivity_cert.verify.rigorous import UNIT_ROUNDOFF, EnclosedMatrix, gamma_bound, inflate

# Most Lyapunov anchors of the detectability family (a failure is cheaper to split than to
# push: a narrower kappa range needs fewer, wider sub-intervals).
FAMILY_ANCHORS = 60

__all__ = ["FAMILY_ANCHORS", "WeakeningFamily", "check_friction_well_posed",
           "check_observer_hurwitz", "check_sliding_detectable", "check_sliding_hurwitz",
           "weakening_family"]


def _hull(*balls: arb) -> arb:
    """The smallest ball containing every given ball."""
    out = balls[0]
    for b in balls[1:]:
        out = out.union(b)
    return out


def _ends(x: arb) -> tuple[arb, arb]:
    return arb(x.lower()), arb(x.upper())


def _times(a: arb, b: arb) -> arb:
    """a b as the hull of the products of the ends (arb's midpoint-radius product of two wide
    balls is wider: [-2, -1/3] x [1e4, 2e4] would contain 0)."""
    return _hull(*(x * y for x in _ends(a) for y in _ends(b)))


def _over(a: arb, b: arb) -> arb | None:
    """a / b by the ends (None when b is not proved away from 0)."""
    if not (b > 0 or b < 0):
        return None
    lo, hi = _ends(b)
    return _times(a, _hull(1 / lo, 1 / hi))


def _onset_slope(law: type[FrictionLaw], prm: dict[str, arb], delta0: arb) -> arb | None:
    """mu'(delta_0) of one element, enclosed by the ends of monotone factors (None: not
    decided over the box)."""
    if issubclass(law, Coulomb | StaticKinetic):
        return arb(0)
    rate = _over(arb(1), prm["d_c"])
    if rate is None:
        return None
    if issubclass(law, SlipWeakening):
        decay = _hull(*((-x).exp() for x in _ends(_times(delta0, rate))))
        return _times(_times(prm["dmu"], rate), decay)
    if issubclass(law, LinearSlipWeakening):
        if delta0 < prm["d_c"]:
            return _times(-(prm["mu_s"] - prm["mu_d"]), rate)
        return arb(0) if delta0 >= prm["d_c"] else None
    return None


@dataclass(frozen=True)
class WeakeningFamily:
    """W0(p) = kappa(p) W0(v) over the box: the vertex v, its parameter set and the ball of
    kappa (None, with ``reason``, when W0 does not scale along one direction over this box:
    then the sliding checks are not provable)."""

    vertex: dict[str, float]
    params: ParameterSet
    kappa: arb | None
    reason: str


def _strength(model: BoxModel, balls: dict[str, arb]) -> arb | None:
    """phi(p) sigma-factor(p): W0 at the point(s) ``balls`` is proportional to it.

    phi is the onset slope mu'(delta_0), the same for every element when the box spans the
    law or delta_0 (checked by the caller); otherwise it does not vary and only the stress
    factor counts (phi = 1, whatever each element's own slope).
    """
    ref = model.reference
    slope: arb | None = arb(1)
    if model.kinds & {"law", "delta0"}:
        g = element_groups(ref)[0][0]
        prm = dict(g.prm)
        names = dict(zip(LAW_KEYS[ref.friction.name], prm, strict=True))
        for key, ball in balls.items():
            if model.box.axis(key).kind == "law":
                prm[names[key.partition(".")[2]]] = ball
        slope = _onset_slope(type(ref.friction), prm,
                             balls.get("friction.initial_slip", g.delta0))
    factor = model.stress_factor(balls)
    if slope is None:
        return None
    return slope if factor is None else _times(slope, factor)


def weakening_family(model: BoxModel) -> WeakeningFamily:
    """How W0 varies over the box (module docstring)."""
    ref = model.reference
    if model.kinds & {"law", "delta0"}:
        columns = [*ref.friction.parameter_columns(ref.n).values(), ref.initial_slip]
        if not all(np.all(c == c[0]) for c in columns):
            return WeakeningFamily({}, ref, None, "the law's parameters or delta_0 differ "
                                                  "between elements, so W0 does not scale "
                                                  "along one direction over the box")
    with precision():
        whole = _strength(model, {a.key: a.ball() for a in model.box.axes})
        best: tuple[float, dict[str, float], ParameterSet, arb] | None = None
        for values, params in zip(model.vertices, model.vertex_sets, strict=True):
            at = _strength(model, {k: point(v) for k, v in values.items()})
            if at is None or whole is None:
                return WeakeningFamily({}, ref, None, "the onset slope mu'(delta_0) is not "
                                                      "decided over the box (delta_0 near d_c "
                                                      "of the linear law)")
            size = abs(nearest(at))
            if best is None or size > best[0]:
                best = (size, values, params, at)
        assert best is not None
        _, vertex, params, at = best
        if at == 0:
            if whole == 0:
                return WeakeningFamily(vertex, params, arb(1), "")
            return WeakeningFamily(vertex, params, None, "W0 vanishes at every vertex but "
                                                         "not over the box")
        kappa = _over(whole, at)
    if kappa is None or not kappa >= 0:
        return WeakeningFamily(vertex, params, None, "the onset slope changes sign over the "
                                                     "box (kappa not proved >= 0)")
    return WeakeningFamily(vertex, params, kappa, "")


def _not_provable(check_id: str, units: str, reason: str, method: str) -> Check:
    return Check(id=check_id, status=Status.FAIL, margin=Margin(-math.inf, -math.inf, units),
                 method=method, detail=f"not provable over this box: {reason}")


def _label(values: dict[str, float]) -> str:
    return ", ".join(f"{k} = {v:.6g}" for k, v in values.items())


def _family_text(fam: WeakeningFamily) -> str:
    return (f"W0 over the box = kappa W0(v), kappa in [{lower(fam.kappa):.6g}, "
            f"{upper(fam.kappa):.6g}], v the vertex {_label(fam.vertex)}")


def check_sliding_hurwitz(model: BoxModel) -> Check:
    """observer_sliding_hurwitz over the box: the vertex's family widened to [0, max kappa]."""
    if "epsilon" in model.kinds:
        return _not_provable(HURWITZ_ID, "1/s", "the sliding error matrix depends on s, "
                             "lambda1 = 1/epsilon and lambda2 = 1/epsilon^2 at once (no "
                             "one-parameter affine family)", "no box method")
    fam = weakening_family(model)
    if fam.kappa is None:
        return _not_provable(HURWITZ_ID, "1/s", fam.reason, "no box method")
    scale = max(upper(fam.kappa), 0.0)
    check = check_observer_sliding_hurwitz(fam.params, weakening_scale=scale)
    method = (f"box: {_family_text(fam)}; the family s kappa W0(v), s in [0, 1], is "
              f"s' W0(v) for s' in [0, {scale:.6g}]: {check.method}")
    witness = None
    if not check.passed and check.witness and "s" in check.witness \
            and check.witness["s"] * scale <= 1.0:
        # inside the vertex's own family: a point of the box where the error grows
        witness = {**check.witness, "vertex": fam.vertex,
                   "s_at_vertex": check.witness["s"] * scale}
    return Check(id=HURWITZ_ID, status=check.status, margin=check.margin, method=method,
                 detail=check.detail, witness=witness,
                 values={**check.values, "kappa_enclosure": [lower(fam.kappa),
                                                             upper(fam.kappa)],
                         "reference_vertex": fam.vertex})


def _injected(params: ParameterSet, s: float, L: np.ndarray) -> EnclosedMatrix:
    """B(s W0) - L C with the rounding of forming it enclosed (no gains)."""
    A = sliding_error_enclosure(params, s, gains=False)
    C = output_matrix(params)
    LC = L @ C
    radius = inflate(A.radius + gamma_bound(params.m) * (np.abs(L) @ np.abs(C))
                     + UNIT_ROUNDOFF * np.abs(A.value - LC))
    return EnclosedMatrix(A.value - LC, radius)


def check_sliding_detectable(model: BoxModel) -> Check:
    """observer_sliding_detectable over the box: one injection certified on the whole family."""
    fam = weakening_family(model)
    if fam.kappa is None:
        return _not_provable(DETECTABLE_ID, "1/s", fam.reason, "no box method")
    lo, hi = max(lower(fam.kappa), 0.0), upper(fam.kappa)
    params = fam.params
    A = sliding_error_enclosure(params, hi, gains=False)
    if not all_finite(A.value, A.radius):
        return overflow_failure(DETECTABLE_ID, sliding_error_overflow(params, hi, gains=False),
                                "1/s", witness={"kappa": hi})
    Ab, exps = balance_matrix(A.value)
    L = stabilizing_injection(Ab, np.ldexp(output_matrix(params), exps[None, :]))
    method = (f"box: {_family_text(fam)}; B(kappa W0(v)) is affine in kappa: one output "
              f"injection L (Schur reordering + Riccati at kappa = {hi:.6g}) with "
              f"B(kappa W0(v)) - L C certified Hurwitz for every kappa in [{lo:.6g}, "
              f"{hi:.6g}] (anchored common-Lyapunov sub-intervals, Rump-verified at both ends) "
              f"proves every (C, B) of the box detectable")
    if L is None:
        return Check(id=DETECTABLE_ID, status=Status.FAIL, margin=Margin(-math.inf,
                     -math.inf, "1/s"), method=method,
                     detail=f"no stabilising injection at kappa = {hi:.6g} (an unstable mode "
                            f"is not detectable there)")
    Lo = np.ldexp(L, exps[:, None])

    def family(t: float) -> EnclosedMatrix:
        kappa = lo if t == 0 else hi if t == 1 else lo + t * (hi - lo)
        return _injected(params, kappa, Lo)

    cert = certify_segment(family, max_anchors=FAMILY_ANCHORS)
    values: dict[str, Any] = {"kappa_enclosure": [lower(fam.kappa), upper(fam.kappa)],
                              "reference_vertex": fam.vertex,
                              "intervals": [list(iv) for iv in cert.intervals]}
    if cert.passed:
        return Check(id=DETECTABLE_ID, status=Status.PASS, margin=Margin(cert.alpha, 1.0, "1/s"),
                     method=method, values=values,
                     detail=(f"one injection makes the sliding error Hurwitz at every onset "
                             f"weakening of the box (decay rate >= {cert.alpha:.4g} 1/s on "
                             f"{len(cert.intervals)} sub-interval(s) of kappa)"))
    return Check(id=DETECTABLE_ID, status=Status.FAIL, margin=Margin(-math.inf, -math.inf,
                 "1/s"), method=method, values=values,
                 detail=f"the injection designed at kappa = {hi:.6g} is not certified on the "
                        f"whole family: {cert.method}")


def _epsilon_ends(model: BoxModel) -> list[tuple[dict[str, float], ParameterSet]]:
    """The box's two epsilon ends (the other keys at the reference corner)."""
    axis = model.box.axis("observer.epsilon")
    corner = model.box.corner()
    return [({**corner, axis.key: e}, model.at({**corner, axis.key: e}))
            for e in sorted({axis.lo, axis.hi})]


def check_observer_hurwitz(model: BoxModel) -> Check:
    """observer_hurwitz over an epsilon box: the error-energy certificate at both ends."""
    from passivity_cert.checks.observer import CHECK_ID

    method = ("box over observer.epsilon: with L1 = 0, D = H0^or + M0 lambda2 L2 C_m is affine "
              "in lambda2 = 1/epsilon^2; the error-energy certificate (Rump's test on M0, "
              "K0^or and sym D, rounding enclosed) at both ends proves sym D > 0 for every "
              "epsilon in between, M0 and K0^or do not depend on epsilon")
    results = [certify_dissipation(p) for _, p in _epsilon_ends(model)]
    if all(r.passed for r in results):
        worst = min((r.dissipation for r in results), key=lambda m: m.absolute)
        return Check(id=CHECK_ID, status=Status.PASS, margin=worst, method=method,
                     detail=f"certified Hurwitz by the error energy at every epsilon of the "
                            f"box (dissipation lambda_min(sym D) > {worst.absolute:.6g} Pa s/m)")
    why = next(r.method for r in results if not r.passed)
    return _not_provable(CHECK_ID, "1/s", f"the error-energy certificate does not hold at an "
                         f"end of epsilon ({why}); with L1 != 0 A~ is not affine in one "
                         f"parameter", method)


def check_friction_well_posed(model: BoxModel) -> Check:
    """observer_friction_well_posed over an epsilon box: the point check at both ends."""
    ends = _epsilon_ends(model)
    checks = [certify(p, checks=WELL_POSED_ID)[WELL_POSED_ID] for _, p in ends]
    method = ("box over observer.epsilon: the symmetric parts of K0^or (I - lambda1 L1 C_m) "
              "and H0^or + M0 lambda2 L2 C_m are affine in lambda1 = 1/epsilon and lambda2 = "
              "1/epsilon^2, both monotone in epsilon: positive definite at both ends of "
              "epsilon, positive definite in between; the point check at both ends: "
              + checks[0].method)
    for (values, _), c in zip(ends, checks, strict=True):
        if not c.passed:
            return Check(id=WELL_POSED_ID, status=Status.FAIL, margin=c.margin, method=method,
                         detail=f"fails at the end {_label(values)}: {c.detail}",
                         witness={"vertex": values, **(c.witness or {})})
    worst = min(checks, key=lambda c: c.margin.absolute)
    return Check(id=WELL_POSED_ID, status=Status.PASS, margin=worst.margin, method=method,
                 detail=f"well posed at both ends of epsilon, hence at every epsilon of the "
                        f"box (worst end: {worst.detail})")
