"""Validated continuation of the quasi-static equilibrium: the proof of ``pressure_feasibility``.

The equilibrium of :mod:`passivity_cert.checks.feasibility`,

    F1(z) = K^or x + mu(delta_0 + x) A (sigma' - C_p p) - F_s* = 0,
    F2(z, r) = C_t x - r 1_q = 0,                     z = (x, p) in R^(n + q),

is followed along r(s) = d_max s^3 (10 - 15 s + 6 s^2) (eq. ref) segment by segment of
s = t / t_op.  On a segment S = [s_a, s_b] with R = r(S) the Krawczyk operator (R. Krawczyk,
Computing 4 (1969) 187-201; R. E. Moore, "A test for existence of solutions to nonlinear
systems", SIAM J. Numer. Anal. 14 (1977) 611-615; the parametric form of A. Neumaier,
"Interval methods for systems of equations", CUP 1990, section 5.1)

    K(X, R) = z~ - Y F(z~, R) + (I - Y J(X)) (X - z~)

is evaluated on a box X (the hull of the floating-point roots at s_a, s_b and the midpoint,
inflated), with J(X) an interval matrix containing the Jacobian at every point of X (the
friction's slope enclosed over the box's slips, python-flint ``arb``) and Y an approximate
inverse of a floating-point Jacobian: at the segment's centre, or (above ``REUSE_SIZE``
unknowns) at an earlier segment's centre while the test still proves with it, made afresh at
this centre when it fails (any Y gives a valid Krawczyk operator; a poor one only fails).
``K(X, R)`` inside the interior of X proves: for every r in R the equilibrium has exactly one
root z(r) in X, it lies in K(X, R), and every matrix of J(X) is nonsingular, so z(r) is a
continuous curve (implicit function theorem).  Consecutive boxes are chained: the enclosure of
the root at the shared end s_b, computed in the box of segment k, lies inside the box of segment
k + 1, where the root is unique, so both segments follow the same curve.  The first box
contains the loop's start z = 0, an exact root at r = 0 for a law without static drop
(mu_static = mu at delta_0): the curve enclosed is the branch the loop starts on.

Along it dz/dr = J(z(r))^-1 (0, 1_q) is enclosed by the interval linear system over J(X) (the
same preconditioner: V contains Y e + (I - Y J(X)) V in its interior), and the check's
quantities are bounded over the segment: the effective stress sigma' - C_p p and the well
pressure p_inf = p + C_h^-1 (dp/dr) r3 (eq. pinfnom at p = p_bar).

Arithmetic: matrix products in floating point with the a-priori bound
``|fl(A B) - A B| <= gamma_k |A| |B|`` (any order, FMA or not) plus an underflow floor, all
radii rounded up (:func:`passivity_cert.verify.rigorous.inflate`), per element scalar closed
forms in ``arb``; the Krawczyk test's matrices as products with vectors on the Jacobian's
structure (:mod:`passivity_cert.checks.feasibility_linear`: one (n + q)^3 inverse and product
per preconditioner, O((n + q)^2 q) per test).  A segment whose test fails is bisected down to
``MAX_BISECTIONS`` levels; then the check fails as "not proved" with the segment and the
component that failed.  Above ``REUSE_SIZE`` unknowns the walk remembers the depth that last
proved: shallower segments are split untested until ``COARSEN_AFTER`` proofs at that depth.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from flint import arb
from numpy.typing import NDArray

from passivity_cert.checks.feasibility_drift import (
    BITS,
    Drift,
    LinearIteration,
    TubeSlice,
    law_balls,
    linear_iteration,
    make_drift,
    residual_enclosure,
    second_derivative,
)
from passivity_cert.checks.feasibility_equilibrium import (
    EquilibriumData,
    box_terms,
    float_jacobian,
    interval_jacobian,
    residual,
    stress_interval,
)
from passivity_cert.checks.feasibility_linear import (
    IterationMatrix,
    Preconditioner,
    PreconditionerSource,
    ball_mid_rad,
    ends,
    interval_product,
    mid_rad,
    rounded,
)
from passivity_cert.verify.enclosure import lower, point, precision, upper
from passivity_cert.verify.rigorous import UNIT_ROUNDOFF, inflate

__all__ = ["MAX_BISECTIONS", "PathEnclosure", "SegmentBounds", "Tube", "contraction",
           "drift_at", "drift_slice", "enclose_path", "floors", "reference_slip"]

Vector = NDArray[np.float64]
# Halvings of a grid segment before it is reported "not proved".
MAX_BISECTIONS = 8
# Above this many unknowns (n + q) a preconditioner serves the segments it proves (an
# (n + q)^3 inverse and product each otherwise) and the walk keeps a step-size memory; below,
# every segment gets its own, as cheap as the rest of its test, and every depth is tried.
REUSE_SIZE = 300
# Segments proved at one depth of bisection before the walk tries one level shallower.
COARSEN_AFTER = 4
# Epsilon-inflation rounds (Rump) on one segment before it is bisected; with a Y made elsewhere
# the rounds stop once the excess fails to shrink by STALE_RATE (a fresh Y is made instead).
INFLATION_ROUNDS = 6
INFLATION = 0.1
STALE_RATE = 0.5


def _unit(size: int, q: int) -> Vector:
    """e = (0_n, 1_q) = -dF/dr."""
    e = np.zeros(size)
    e[size - q:] = 1.0
    return e


def _box_ends(centre: Vector, spread: Vector) -> tuple[Vector, Vector]:
    return ends(centre, rounded(centre, spread))


def _predicted(centre: Vector, tangent: Vector, curve: Vector, d: arb
               ) -> tuple[Vector, Vector]:
    """The predictor centre + t d + a d^2 over the ball d as (mid, rad): rad bounds the
    change over the ball and the roundings of the products (not of the final sum with the
    centre, which the callers' ``rounded`` adds)."""
    (d_mid,), (d_rad,) = ball_mid_rad([d])
    step = tangent + curve * d_mid
    move = step * d_mid
    change = np.abs(tangent) * d_rad + np.abs(curve) * ((2.0 * abs(d_mid) + d_rad) * d_rad)
    roundings = 2.0 * UNIT_ROUNDOFF * (np.abs(curve) * (d_mid * d_mid) + 2.0 * np.abs(move))
    return centre + move, inflate(change + roundings)


@dataclass(frozen=True)
class Tube:
    """A proved tube: for every r in [r_c - rho, r_c + rho] the equilibrium has exactly one
    root in ``z~(r) + [-radius, radius]`` and it lies in ``z~(r) + [-root, root]``, z~(r) =
    centre + tangent (r - r_c) + curve (r - r_c)^2; ``slope`` bounds |dz/dr - tangent|;
    ``terms`` (:func:`jacobian_terms`) enclose mu A and d over that uniqueness box."""

    centre: Vector
    tangent: Vector
    curve: Vector
    r_c: float
    rho: float
    radius: Vector
    root: Vector
    slope: Vector
    terms: tuple[Vector, Vector, Vector, Vector]

    def slice(self, r: arb, spread: str = "root") -> tuple[Vector, Vector]:
        """Float ends of the tube's cross-section over the ball r (``spread``: "root" the
        root enclosure, "radius" the uniqueness box)."""
        mid, width = _predicted(self.centre, self.tangent, self.curve, r - point(self.r_c))
        return _box_ends(mid, getattr(self, spread) + width)

    def hull(self) -> tuple[Vector, Vector]:
        """(mid, rad) of the root enclosure over the whole segment."""
        return self.centre, rounded(self.centre, self.root + _spread(self.tangent, self.curve,
                                                                     self.rho))


def _spread(tangent: Vector, curve: Vector, rho: float) -> Vector:
    """An upper bound of |t d + a d^2| over |d| <= rho."""
    return inflate(np.abs(tangent) * rho + inflate(np.abs(curve) * inflate(rho * rho)))


class _Preconditioners:
    """The preconditioner Y of the tubes: with ``reuse`` the last one made, reused while it
    proves segments and made afresh at a segment's centre when the test fails with one made
    elsewhere, and linear in r about the centre it was made at (its ``drift``,
    :mod:`passivity_cert.checks.feasibility_drift`); without, a fresh one (double precision,
    constant) for every segment."""

    def __init__(self, reuse: bool, scale: Vector) -> None:
        self.reuse, self.source = reuse, PreconditionerSource(scale if reuse else None)
        self.last: Preconditioner | None = None
        self.drift: Drift | None = None

    @property
    def current(self) -> Preconditioner | None:
        """The preconditioner to try first (None: make one)."""
        return self.last if self.reuse else None

    def at(self, data: EquilibriumData, centre: Vector, r_c: float) -> Preconditioner | str:
        """A fresh Y at ``centre`` of r_c (it becomes the current one), or why there is
        none."""
        self.last = self.drift = None
        try:
            self.last = self.source.fresh(float_jacobian(data, centre), centre)
        except np.linalg.LinAlgError:
            return "the Jacobian at the segment's midpoint is singular"
        if self.reuse:
            self.drift = drift_at(data, centre, r_c, self.last.solve(_unit(centre.size,
                                                                           data.q)))
        return self.last


def drift_at(data: EquilibriumData, centre: Vector, r_c: float, tangent: Vector) -> Drift:
    """The drift of a preconditioner made at the root ``centre`` of r_c along ``tangent``
    (:func:`~passivity_cert.checks.feasibility_drift.make_drift`)."""
    return make_drift(*box_terms(data, centre, centre), data.relation, centre, r_c, tangent)


def _tube(data: EquilibriumData, centre: Vector, r_c: float, rho: float,
          need: tuple[arb, Vector, Vector] | None, floor: Vector,
          preconditioners: _Preconditioners) -> Tube | str:
    """The Krawczyk test on the tube around ``centre`` (:func:`_krawczyk`) with the current
    preconditioner, and with a fresh one at ``centre`` when that fails and was made elsewhere.
    Returns the tube, or what failed (an overflow or NaN is a non-finite image: not proved)."""
    with np.errstate(over="ignore", invalid="ignore"):
        pre = preconditioners.current
        if pre is not None:
            tube = _krawczyk(data, pre, preconditioners.drift, centre, r_c, rho, need, floor)
            if not isinstance(tube, str) or pre.made_at(centre):
                return tube
            del pre                         # freed before its successor is made (memory)
        pre = preconditioners.at(data, centre, r_c)
        if isinstance(pre, str):
            return pre
        return _krawczyk(data, pre, preconditioners.drift, centre, r_c, rho, need, floor)


def drift_slice(data: EquilibriumData, drift: Drift, centre: Vector, tangent: Vector,
                curve: Vector, r_c: float, rho: float, radius: Vector,
                terms: tuple[Vector, Vector, Vector, Vector]) -> TubeSlice:
    """A tube (its predictor, half-length rho about r_c and box radius) as the drift's
    enclosure of Delta needs it, ``terms`` enclosing mu A and d over its hull."""
    n, x0 = data.n, drift.z0[:data.n]
    lo, hi = _box_ends(centre, radius + _spread(tangent, curve, rho))
    balls = law_balls(data.law.name, data.prm, data.delta0, data.area_mid_rad,
                      np.minimum(lo[:n], x0), np.maximum(hi[:n], x0))
    moved = inflate(radius + inflate(np.abs(curve) * inflate(rho * rho)))
    return TubeSlice(centre, tangent, r_c, rho, moved, terms,
                     stress_interval(data, *mid_rad(lo[n:], hi[n:])), balls)


def _tangent(data: EquilibriumData, pre: Preconditioner, centre: Vector, unit: Vector
             ) -> Vector:
    """The predictor's direction t ~ J(centre)^-1 e: Y e, refined by two steps
    t + Y (e - J t) with the Jacobian at ``centre`` when Y was made elsewhere (any t is valid;
    a good one keeps the tube thin)."""
    tangent = pre.solve(unit)
    if not pre.made_at(centre):
        jac = float_jacobian(data, centre)
        for _ in range(2):
            tangent = tangent + pre.solve(unit - jac.times(tangent)[0])
    return tangent


def _curve(data: EquilibriumData, pre: Preconditioner, centre: Vector, tangent: Vector
           ) -> tuple[Vector, tuple[Vector, Vector]]:
    """The predictor's curvature a ~ -1/2 J(c)^-1 F''(c)[t, t] (Y applied, refined twice with
    J(c) when Y was made elsewhere; any a is valid) and J(c) t - e enclosed at the centre."""
    point_terms, (a1, g1, smooth), stress = box_terms(data, centre, centre)
    at_centre = interval_jacobian(point_terms, data.stiffness, data.abs_stiffness,
                                  data.relation, data.ct, data.stiffness_rel_rad)
    zero = np.zeros_like(tangent)
    half = second_derivative(g1, a1, smooth, stress, data.relation, (tangent, zero),
                             data.q)[0]
    curve = -pre.solve(half)
    if not pre.made_at(centre):
        jac = float_jacobian(data, centre)
        for _ in range(2):
            curve = curve - pre.solve(half + jac.times(curve)[0])
    jt_mid, jt_rad = at_centre.times(tangent)
    moving = jt_mid - _unit(centre.size, data.q)
    return curve, (moving, rounded(moving, jt_rad))


def _krawczyk(data: EquilibriumData, pre: Preconditioner, drift: Drift | None, centre: Vector,
              r_c: float, rho: float, need: tuple[arb, Vector, Vector] | None, floor: Vector
              ) -> Tube | str:
    """The Krawczyk test on the tube around the quadratic predictor z~(r) = centre + t d +
    a d^2, d = r - r_c.

    With w = z - z~(r), G(w, r) = F(z~(r) + w, r) and for every r in R: K(E) = -Y G(0, R) +
    (I - Y J(Z)) E, Z the tube's hull, G(0, R) enclosed to third order in the segment's length
    (:func:`~passivity_cert.checks.feasibility_drift.residual_enclosure`), Y linear in r with a
    ``drift``.  K(E) inside the interior of E proves the tube (Neumaier 1990, Thm 5.1.7 per r).
    ``need`` = (r, lo, hi): a box that must lie inside the uniqueness box at r (the chaining).
    Returns the tube, or what failed.
    """
    size, q, n = centre.size, data.q, data.n
    unit = _unit(size, q)
    radius = floor.copy()
    tangent = _tangent(data, pre, centre, unit)
    if not np.all(np.isfinite(tangent)):
        return "the Jacobian at the segment's midpoint is singular"
    curve, moving = _curve(data, pre, centre, tangent)
    if not np.all(np.isfinite(curve)):
        return "the Jacobian at the segment's midpoint is singular"
    f = residual(data, centre, point(r_c))
    spread = _spread(tangent, curve, rho)
    velocity = (tangent, inflate(2.0 * np.abs(curve) * rho))
    worst, previous = -1, math.inf
    rate = 1.0 if pre.made_at(centre) else STALE_RATE
    for _ in range(INFLATION_ROUNDS):
        lo, hi = _box_ends(centre, radius + spread)
        terms, (a1, g1, smooth), stress = box_terms(data, lo, hi)
        jac = interval_jacobian(terms, data.stiffness, data.abs_stiffness, data.relation,
                                data.ct, data.stiffness_rel_rad)
        jt_mid, jt_rad = jac.times(tangent)
        moving_box = jt_mid - unit
        g_mid, g_rad = residual_enclosure(
            f, moving, (moving_box, rounded(moving_box, jt_rad)), jac.times(curve),
            second_derivative(g1, a1, smooth, stress, data.relation, velocity, q), rho)
        iteration = (pre.iteration(jac) if drift is None else linear_iteration(
            pre, drift, jac, drift_slice(data, drift, centre, tangent, curve, r_c, rho, radius,
                                         terms)))
        yg_mid, yg_rad = iteration.apply(g_mid, g_rad)
        image = rounded(yg_mid, np.abs(yg_mid) + yg_rad + iteration.abs_times(radius))
        offset = np.zeros(size)
        if need is not None:
            r_need, n_lo, n_hi = need
            pred, width = _predicted(centre, tangent, curve, r_need - point(r_c))
            offset = rounded(pred, np.maximum(n_hi - pred, pred - n_lo)
                             + inflate(width + UNIT_ROUNDOFF * np.abs(pred)))
        if not (np.all(np.isfinite(image)) and np.all(np.isfinite(offset))):
            return "the Krawczyk image is not finite"
        if np.all(image < radius) and np.all(offset < radius):
            slope = _slope_enclosure(iteration, jt_mid, jt_rad, unit, floor)
            if slope is None:
                return "the tangent dz/dr is not enclosed (J(X) badly conditioned)"
            return Tube(centre, tangent, curve, r_c, rho, radius, image, slope, terms)
        excess = np.maximum(image, offset) / radius - 1.0
        worst = int(np.argmax(excess))
        if excess[worst] > rate * previous:
            break                       # no contraction: a shorter segment (or fresh Y)
        previous = float(excess[worst])
        radius = (1.0 + INFLATION) * np.maximum(np.maximum(image, offset), radius) + floor
    elements, wells = data.labels or (np.arange(n), np.arange(data.q))
    where = (f"element {elements[worst]}'s slip" if worst < n
             else f"well {wells[worst - n]}'s pressure")
    return f"the Krawczyk image is not inside the box ({where})"


def _slope_enclosure(iteration: IterationMatrix | LinearIteration, jt_mid: Vector,
                     jt_rad: Vector, unit: Vector, floor: Vector) -> Vector | None:
    """A bound w of |dz/dr - t| for dz/dr = J^-1 e, J in J(Z): W = [-w, w] with
    Y (e - J(Z) t) + M W inside its interior (the linear Krawczyk test: J (t + v) = e iff
    v = Y (e - J t) + (I - Y J) v), ``jt`` = J(Z) t enclosed."""
    rest = unit - jt_mid
    y_mid, y_rad = iteration.apply(rest, rounded(rest, jt_rad))
    return contraction(iteration, inflate(np.abs(y_mid) + y_rad), floor)


def contraction(iteration: IterationMatrix | LinearIteration, base: Vector, floor: Vector
                ) -> Vector | None:
    """A vector w > 0 with ``base + |M| w < w`` (``M`` = ``iteration``, base >= 0) by
    epsilon-inflation, or None.  Such a w proves rho(|M|) < 1: every matrix J of the interval
    matrix behind M = I - Y J(Z) is nonsingular (and W = [-w, w] contains the solution of the
    linear Krawczyk fixed point v = b + (I - Y J) v for every |b| <= base)."""
    w = 2.0 * base + floor
    for _ in range(INFLATION_ROUNDS):
        image = rounded(base, base + iteration.abs_times(w))
        if np.all(image < w):
            return image
        w = (1.0 + INFLATION) * np.maximum(image, w) + floor
    return None

# ------------------------------------------------------------------ the path
def reference_slip(data: EquilibriumData, s: float) -> arb:
    """r(s) = d_max s^3 (10 - 15 s + 6 s^2) (eq. ref) as a ball."""
    with precision(BITS):
        t = point(s)
        return data.d_max * t**3 * (10 - 15 * t + 6 * t * t)


def _reference_rate(data: EquilibriumData, s_lo: float, s_hi: float) -> arb:
    """r3 = dr/dt = d_max / t_op 30 s^2 (1 - s)^2 over s in [s_lo, s_hi]."""
    with precision(BITS):
        t = point(s_lo).union(point(s_hi))
        return data.d_max / data.t_op * 30 * t * t * (1 - t) ** 2


@dataclass(frozen=True)
class SegmentBounds:
    """What holds on one proved segment of the path, for every r in [r_lo, r_hi].

    ``stress_lo`` bounds every element's effective stress from below; ``well_lo``/``well_hi``
    enclose every well pressure; ``slip_lo`` bounds the slips from below.
    """

    s_lo: float
    s_hi: float
    r_lo: float
    r_hi: float
    stress_lo: Vector
    stress_hi: Vector
    well_lo: Vector
    well_hi: Vector
    slip_lo: Vector


@dataclass(frozen=True)
class PathEnclosure:
    """The proved path: its segments in order (from s = 0), and, when it stops short of
    s = 1, why (``failure``: what could not be proved, with the segment)."""

    segments: tuple[SegmentBounds, ...]
    failure: dict[str, Any] | None
    bisections: int

    @property
    def complete(self) -> bool:
        return self.failure is None


def _bounds(data: EquilibriumData, tube: Tube, s_lo: float, s_hi: float, r: arb
            ) -> SegmentBounds:
    """The check's quantities bounded over one proved segment."""
    n = data.n
    z_mid, z_rad = tube.hull()
    s_mid, s_rad = stress_interval(data, z_mid[n:], z_rad[n:])
    stress_lo, stress_hi = ends(s_mid, s_rad)
    rate = _reference_rate(data, s_lo, s_hi)
    with precision(BITS):
        rates = [arb(float(m), float(w)) * rate
                 for m, w in zip(tube.tangent[n:], tube.slope[n:], strict=True)]
    dt_mid, dt_rad = ball_mid_rad(rates)
    ci_mid, ci_rad = data.ch_inv
    w_mid, w_rad = interval_product(ci_mid, ci_rad, dt_mid, dt_rad)
    well_mid = z_mid[n:] + w_mid
    well_lo, well_hi = ends(well_mid, rounded(well_mid, z_rad[n:] + w_rad))
    return SegmentBounds(s_lo=s_lo, s_hi=s_hi, r_lo=lower(r), r_hi=upper(r),
                         stress_lo=stress_lo, stress_hi=stress_hi, well_lo=well_lo,
                         well_hi=well_hi, slip_lo=ends(z_mid[:n], z_rad[:n])[0])


def _overflowed(bounds: SegmentBounds) -> str | None:
    """The first quantity of a segment's bounds that is inf or NaN (None: all finite)."""
    for name, values in (("the effective stresses", (bounds.stress_lo, bounds.stress_hi)),
                         ("the well pressures p_inf = p + C_h^-1 (dp/dr) r3",
                          (bounds.well_lo, bounds.well_hi)),
                         ("the slips", (bounds.slip_lo,)),
                         ("the reference slip", (bounds.r_lo, bounds.r_hi))):
        if not all(np.all(np.isfinite(v)) for v in values):
            return name
    return None


def floors(data: EquilibriumData) -> Vector:
    """Least radius of the boxes per unknown: 1e-12 of the slip and stress scales."""
    sig_mid, _ = data.stress_mid_rad
    slip = 1e-12 * max(upper(abs(data.d_max)), 1e-300)
    return np.concatenate([np.full(data.n, slip),
                           np.full(data.q, 1e-12 * max(float(np.max(np.abs(sig_mid))), 1.0))])


def _centre(r: arb) -> tuple[float, float]:
    """(r_c, rho) with the ball r inside [r_c - rho, r_c + rho]."""
    (r_c,), (rho,) = ball_mid_rad([r])
    return float(r_c), float(rho)


class _Walker:
    """Segment-by-segment proof along s (module docstring)."""

    def __init__(self, data: EquilibriumData, guides: Callable[..., Vector | None],
                 violated: Callable[[SegmentBounds], dict[str, Any] | None],
                 undecided: Callable[[SegmentBounds], dict[str, Any] | None],
                 lift: Callable[[SegmentBounds], SegmentBounds] | None = None,
                 extra: Callable[[Tube], str | None] | None = None) -> None:
        self.data = data
        self.lift, self.extra = lift, extra
        self.solve = guides
        self.violated = violated
        self.undecided = undecided
        self.floor = floors(data)
        self.segments: list[SegmentBounds] = []
        self.bisections = 0
        self.unsure: dict[str, Any] | None = None
        economical = data.n + data.q > REUSE_SIZE
        self.preconditioners = _Preconditioners(reuse=economical, scale=self.floor)
        # the depth that proved the last segments: shallower ones are split without a test
        # (they failed just before); one level shallower again after ``coarsen_after``
        # proofs at that depth, twice as many after each such try that failed
        self.depth_hint, self.proved_at_hint = 0, 0
        self.coarsen_after, self.coarsened = COARSEN_AFTER, False
        self.memory = economical

    def _learn(self, depth: int, proved: bool) -> None:
        """Update the step-size memory after a test at ``depth`` (kept above REUSE_SIZE)."""
        if not self.memory:
            return
        if not proved:
            if self.coarsened:
                self.coarsen_after *= 2
            self.depth_hint, self.proved_at_hint, self.coarsened = depth + 1, 0, False
            return
        self.proved_at_hint = self.proved_at_hint + 1 if depth == self.depth_hint else 1
        self.depth_hint, self.coarsened = depth, False
        if self.proved_at_hint >= self.coarsen_after and depth > 0:
            self.depth_hint, self.proved_at_hint, self.coarsened = depth - 1, 0, True

    def segment(self, s_a: float, s_b: float, guide: tuple[Vector, float],
                end: tuple[arb, Vector, Vector], depth: int
                ) -> tuple[tuple[Vector, float], tuple[arb, Vector, Vector]] | dict[str, Any]:
        """Prove [s_a, s_b] from the root enclosure ``end`` = (r(s_a), lo, hi), which must lie
        in this segment's uniqueness box; ``guide`` = (a float root, its s) to continue the
        segment's centre from.  Returns the segment's centre (root, s) and the root enclosure
        at s_b, or a failure (after bisection).  A segment shallower than ``depth_hint`` is
        split untested (the walk's step-size memory: it decides only which segments are
        tested, never what a test proves)."""
        data = self.data
        r = reference_slip(data, s_a).union(reference_slip(data, s_b))
        s_m = 0.5 * (s_a + s_b)
        final = depth >= MAX_BISECTIONS or s_b - s_a <= 4 * math.ulp(s_b)
        what = "no floating-point root found by continuation (a fold of the branch?)"
        if depth >= self.depth_hint or final:
            pre = self.preconditioners.current
            z_m = self.solve(guide[0], guide[1], s_m, None if pre is None else pre.solve)
            result = None if z_m is None else self._prove(s_a, s_b, z_m, end, r, final)
            self._learn(depth, result is not None and not isinstance(result, str))
            if isinstance(result, dict):
                return result
            if result is not None and not isinstance(result, str):
                return (z_m, s_m), result
            what = what if result is None else result
        if not final:
            self.bisections += 1
            left = self.segment(s_a, s_m, guide, end, depth + 1)
            if isinstance(left, dict):
                return left
            return self.segment(s_m, s_b, left[0], left[1], depth + 1)
        return {"status": "not proved", "condition": "path not enclosed", "what": what,
                "s_interval": [s_a, s_b], "r_interval_m": [lower(r), upper(r)]}

    def _prove(self, s_a: float, s_b: float, z_m: Vector, end: tuple[arb, Vector, Vector],
               r: arb, final: bool) -> tuple[arb, Vector, Vector] | dict[str, Any] | str:
        """The tube of one segment and its bounds: the root enclosure at s_b, a proved
        violation (witness), or what failed.  On a ``final`` segment (no more bisection) a
        condition the bounds do not decide is recorded and the walk goes on."""
        data = self.data
        r_c, rho = _centre(r)
        tube = _tube(data, z_m, r_c, rho, end, self.floor, self.preconditioners)
        if isinstance(tube, str):
            return tube
        if self.extra is not None:
            unproved = self.extra(tube)
            if unproved is not None:
                return unproved
        bounds = _bounds(data, tube, s_a, s_b, r)
        if self.lift is not None:
            bounds = self.lift(bounds)
        bad = self.violated(bounds)
        if bad is not None:
            self.segments.append(bounds)
            return {**bad, "status": "violated", "s_interval": [s_a, s_b],
                    "r_interval_m": [bounds.r_lo, bounds.r_hi]}
        unsure = self.undecided(bounds)
        overflow = None if unsure is None or not final else _overflowed(bounds)
        if overflow is not None:   # undecided by an inf or NaN at the deepest level: stop
            return {"status": "not proved", "condition": unsure["condition"],
                    "what": f"the computation overflowed: the bound of {overflow} is not "
                            f"finite in floating point (extreme or subnormal inputs, e.g. "
                            f"actuation.diffusion or reference.t_op)",
                    "overflow": overflow, "s_interval": [s_a, s_b],
                    "r_interval_m": [bounds.r_lo, bounds.r_hi]}
        if unsure is not None:
            if not final:
                return f"bounds undecided on the segment ({unsure['condition']})"
            if self.unsure is None:      # the path goes on: a later segment may prove it
                self.unsure = {**unsure, "status": "not proved", "s_interval": [s_a, s_b],
                               "r_interval_m": [bounds.r_lo, bounds.r_hi],
                               "what": f"the enclosure does not decide: "
                                       f"{unsure['condition']}"}
        r_b = reference_slip(data, s_b)
        b_lo, b_hi = tube.slice(r_b)
        self.segments.append(bounds)
        return r_b, b_lo, b_hi


def enclose_path(data: EquilibriumData, s_grid: Vector,
                 guides: Callable[..., Vector | None],
                 violated: Callable[[SegmentBounds], dict[str, Any] | None],
                 undecided: Callable[[SegmentBounds], dict[str, Any] | None],
                 start: Vector, lift: Callable[[SegmentBounds], SegmentBounds] | None = None,
                 extra: Callable[[Tube], str | None] | None = None) -> PathEnclosure:
    """Prove the branch through ``start`` at s = 0 over the segments of ``s_grid``.

    Parameters
    ----------
    data : EquilibriumData
    s_grid : ndarray
        Increasing points of s = t / t_op from 0 to 1 (the segments before bisection).
    guides : callable
        ``guides(z, s_from, s_to, precondition)``: a floating-point root at s_to continued
        from the root z at s_from, or None; ``precondition`` is the tubes' current
        preconditioner Y as a function v -> Y v (None before the first).
    violated, undecided : callable
        On a proved segment's bounds: a witness when a condition fails for every r of the
        segment (a proved violation: the walk stops), or when it is not decided (the segment
        is bisected); None otherwise.
    start : ndarray
        The root at s = 0 (the loop's start z = 0 when ``data.starts_at_rest``).
    lift : callable or None
        Maps a segment's bounds on ``data``'s unknowns to the set's (a mirror half's bounds
        to every element and well) before ``violated`` and ``undecided`` see them.
    extra : callable or None
        A further proof on each tube (None when it holds, else what failed: the segment is
        then bisected like one whose Krawczyk test failed).
    """
    walker = _Walker(data, guides, violated, undecided, lift, extra)
    z = np.asarray(start, dtype=float)
    guide = (z, 0.0)
    end = (reference_slip(data, 0.0), z.copy(), z.copy())
    failure = None
    for s_a, s_b in itertools.pairwise(s_grid):
        result = walker.segment(float(s_a), float(s_b), guide, end, 0)
        if isinstance(result, dict):
            failure = result
            break
        guide, end = result
    if failure is None:
        failure = walker.unsure
    return PathEnclosure(segments=tuple(walker.segments), failure=failure,
                         bisections=walker.bisections)
