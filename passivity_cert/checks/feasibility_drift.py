"""How a tube of ``pressure_feasibility`` follows r: the quadratic predictor and a Y linear in r.

Both lengthen the segments of the validated continuation
(:mod:`passivity_cert.checks.feasibility_enclosure`) and let a preconditioner serve more of
them: each (n + q)^3 inverse and product is what a segment costs at n = 10,000.

**Quadratic predictor.**  The tube follows z~(r) = c + t d + a d^2, d = r - r_c, with
a ~ -1/2 J(c)^-1 F''(c)[t, t] (the root curve's second derivative; any a is valid), and
G(0, r) = F(z~(r), r) is enclosed to third order in the segment's length
(:func:`residual_enclosure`): the Taylor form with the Lagrange remainder needs F'' over the
box, per element 1/2 mu'' A h v_x^2 - mu' A v_x (C_p v_p) (:func:`second_derivative`, mu'' as
the divided differences of mu', ``DERIVATIVES``), intersected with the mean-value form.

**Preconditioner linear in r** (above ``feasibility_enclosure.REUSE_SIZE`` unknowns, where a
Y serves several segments).  With a constant Y0 ~ J(z0)^-1, made at the root z0 of r0, the
iteration matrix of a tube around r has the first-order term Y0 (J(z(r)) - J(z0)) ~ (r - r0)
Y0 J': it limits how far a Y serves (benchmarks/certificate_scaling.md: |I - Y J| E / E is
0.25-0.6 with a Y made at the tube's centre, 0.6-1.4 with the previous tube's).  The
Krawczyk operator of each r may take its own matrix (Neumaier 1990, Thm 5.1.7 holds per r for
any), so here it takes

    Y(r) = Y0 - s Y0 J' Y0,                                  s = r - r0,

with J' = [[diag(j), -diag(beta) C_p], [0, 0]] a floating-point estimate of dJ/dr at z0 along
the tangent t0 (K and C_t do not move with r; j and beta are any floats, the proof does not
depend on them being the derivative).  With C = I - Y0 J0 (J0 the float Jacobian at z0) and
Delta(r) = J(z) - J0 - s J' for z in the tube's cross-section at r, exactly

    I - Y(r) J = (I - s Y0 J') M0 + s^2 (Y0 J')^2,             M0 = C - Y0 Delta,

and every term is of second order in the distance from (z0, r0): :class:`LinearIteration`
bounds it on vectors by products with |Y0|, |C| and the sparse |J'| (M0 as the constant-Y
iteration matrix does, :class:`~passivity_cert.checks.feasibility_linear.IterationMatrix`).

Delta's entries (diagonal and n x q block) are enclosed per element in centred form about z0:
on the tube z = c + t (r - r_c) + w, |w| <= E (the predictor's a (r - r_c)^2 included in E),
so z - z0 = t s + u with the exact u = c - z0 - t (r_c - r0) + w, and with
g = mu'(delta_0 + x) A, a = mu(delta_0 + x) A, h = sigma' - C_p p,

    d(z) - d(z0) - s j  = s (g'(H) t_x h(P) - g(x0) (C_p t_p) - j) + g'(H) h(P) u_x
                          - g(x0) (C_p u_p),
    a(x) - a(x0) - s beta = s (a'(H) t_x - beta) + a'(H) u_x,

g'(H) and a'(H) the divided differences of mu' and mu over the hull H of x0 and the tube's
slips (``DERIVATIVES``), P the tube's pressures; each intersected with the plain
enclosure d(Z) - d(z0) - S j (resp. a), both containing the exact value.  Where mu' has no
divided-difference bound (the kink of the linear law) only the plain one is used.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from flint import arb
from numpy.typing import NDArray

from passivity_cert.checks.feasibility_linear import (
    IterationMatrix,
    Preconditioner,
    StructuredJacobian,
    ball_mid_rad,
    elementwise,
    ends,
    mid_rad,
    plus,
    product,
    rounded,
    upper_product,
)
from passivity_cert.verify.enclosure import precision
from passivity_cert.verify.rigorous import UNIT_ROUNDOFF, inflate

__all__ = ["DERIVATIVES", "Drift", "LinearIteration", "TubeSlice", "law_balls",
           "make_drift"]

Vector = NDArray[np.float64]
MidRad = tuple[Vector, Vector]
# Working precision of the per-element closed forms (results are rounded outwards to floats).
BITS = 80


def _weakening(prm: dict[str, arb], delta: arb) -> tuple[arb, arb | None]:
    slope = prm["dmu"] / prm["d_c"] * (-delta / prm["d_c"]).exp()
    return slope, -slope / prm["d_c"]      # mu'' = -mu' / d_c at every point


def _linear(prm: dict[str, arb], delta: arb) -> tuple[arb, arb | None]:
    slope = -(prm["mu_s"] - prm["mu_d"]) / prm["d_c"]
    if delta < prm["d_c"]:
        return slope, arb(0)
    if delta > prm["d_c"]:
        return arb(0), arb(0)
    # the kink: every divided difference of mu lies in the hull; mu' jumps (none of mu')
    return slope.union(arb(0)), None


def _constant(prm: dict[str, arb], delta: arb) -> tuple[arb, arb | None]:
    return arb(0), arb(0)


DERIVATIVES: dict[str, Callable[[dict[str, arb], arb], tuple[arb, arb | None]]] = {
    "coulomb": _constant,
    "static_kinetic": _constant,
    "slip_weakening": _weakening,
    "linear_slip_weakening": _linear,
}
"""Per law, over the ball ``delta``: a ball containing every divided difference
(mu(a) - mu(b)) / (a - b) (the range of mu' where mu is smooth), and one containing every
(mu'(a) - mu'(b)) / (a - b), or None where there is none (mu' not continuous there)."""


def law_balls(law: str, prm: Sequence[dict[str, arb]], delta0: Sequence[arb],
              area: MidRad, lo: Vector, hi: Vector
              ) -> tuple[MidRad, MidRad, NDArray[np.bool_]]:
    """Per element over slips x in [lo, hi] (floats, lo <= hi): a'(X) = mu' A and
    g'(X) = mu'' A as (mid, rad) (``DERIVATIVES``), and where g'(X) exists (a mask; 0
    elsewhere)."""
    x_mid, x_rad = mid_rad(lo, hi)
    derivatives = DERIVATIVES[law]
    with precision(BITS):
        pairs = [derivatives(p, d0 + arb(m, w)) for p, d0, m, w in
                 zip(prm, delta0, x_mid.tolist(), x_rad.tolist(), strict=True)]
    slopes, curves = [s for s, _ in pairs], [c for _, c in pairs]
    smooth = np.array([c is not None for c in curves], dtype=bool)
    a1 = elementwise(*ball_mid_rad(slopes), *area)
    g1 = elementwise(*ball_mid_rad([arb(0) if c is None else c for c in curves]), *area)
    return a1, g1, smooth


@dataclass(frozen=True)
class Drift:
    """J' = [[diag(j), -diag(beta) C_p], [0, 0]] of a preconditioner made at (z0, r0) (module
    docstring), with the exact terms at z0 the enclosure of Delta starts from: g(x0) =
    mu'(delta_0 + x0) A, d(z0) = g(x0) (sigma' - C_p p0) and a(x0) = mu(delta_0 + x0) A,
    each (mid, rad)."""

    r0: float
    z0: Vector
    j: Vector
    beta: Vector
    relation: Vector
    abs_relation: Vector
    g0: MidRad
    d0: MidRad
    a0: MidRad

    @property
    def n(self) -> int:
        return self.j.size

    def abs_times(self, v: Vector) -> Vector:
        """An upper bound of |J'| v, v >= 0."""
        n = self.n
        top = inflate(inflate(np.abs(self.j) * v[:n])
                      + inflate(np.abs(self.beta) * upper_product(self.abs_relation, v[n:])))
        return np.concatenate([top, np.zeros(v.size - n)])

    def times(self, mid: Vector, rad: Vector) -> MidRad:
        """J' [mid -+ rad] enclosed."""
        n, zero = self.n, np.zeros(self.n)
        jx = elementwise(self.j, zero, mid[:n], rad[:n])
        cp = product(self.relation, mid[n:], rad[n:], abs_a=self.abs_relation)
        top = plus(*jx, *elementwise(-self.beta, zero, *cp))
        tail = np.zeros(mid.size - n)
        return np.concatenate([top[0], tail]), np.concatenate([top[1], tail])


def make_drift(terms: tuple[Vector, Vector, Vector, Vector],
               balls: tuple[MidRad, MidRad, NDArray[np.bool_]], stress: MidRad,
               relation: Vector, z0: Vector, r0: float, tangent: Vector) -> Drift:
    """The drift of a preconditioner made at the root z0 of r0 (floats) along ``tangent``,
    from the Jacobian's terms at z0 (mu A and d, ``feasibility_equilibrium.box_terms`` of the
    point), the law's balls there (:func:`law_balls`) and ``stress`` = sigma' - C_p p0."""
    n = relation.shape[0]
    g0, g1, _ = balls
    t_x, t_p = tangent[:n], tangent[n:]
    j = g1[0] * stress[0] * t_x - g0[0] * (relation @ t_p)
    return Drift(r0=r0, z0=z0.copy(), j=j, beta=g0[0] * t_x, relation=relation,
                 abs_relation=np.abs(relation), g0=g0, d0=(terms[2], terms[3]),
                 a0=(terms[0], terms[1]))


@dataclass(frozen=True)
class TubeSlice:
    """What the enclosure of Delta needs of a tube: its centre c and tangent t at r_c, the
    half-length rho, the radius E of w, the plain enclosures ``terms`` = (a(Z), d(Z)) over
    its hull Z (``feasibility_equilibrium.jacobian_terms``: mu A and d, mid and rad each),
    h(P) = sigma' - C_p p over its pressures and the law's divided differences over the
    hull of x0 and its slips (:func:`law_balls`)."""

    centre: Vector
    tangent: Vector
    r_c: float
    rho: float
    radius: Vector
    terms: tuple[Vector, Vector, Vector, Vector]
    stress: MidRad
    balls: tuple[MidRad, MidRad, NDArray[np.bool_]]


def _negated(a: MidRad) -> MidRad:
    return -a[0], a[1]


def _intersection(a: MidRad, b: MidRad) -> MidRad:
    """Both contain the exact values: their intersection does (b where it would be empty,
    which exact arithmetic excludes)."""
    a_lo, a_hi = ends(*a)
    b_lo, b_hi = ends(*b)
    lo, hi = np.maximum(a_lo, b_lo), np.minimum(a_hi, b_hi)
    empty = ~(lo <= hi)
    return mid_rad(np.where(empty, b_lo, lo), np.where(empty, b_hi, hi))


def _times(a: MidRad, v: Vector) -> MidRad:
    """[a] v for a float vector v (exact)."""
    return elementwise(*a, v, np.zeros_like(v))


def linear_iteration(pre: Preconditioner, drift: Drift, jac: StructuredJacobian,
                     tube: TubeSlice) -> LinearIteration:
    """I - Y(r) J(z) for every r of the tube and z of its cross-section at r (module
    docstring); ``jac`` = J over the tube's hull (its C_t and stiffness radii)."""
    ref, n = pre.ref, drift.n
    if not np.array_equal(ref.ct[0], jac.ct[0]):
        raise ValueError("the preconditioner's C_t differs from the Jacobian's")
    zero = np.zeros(n)
    c, t, z0 = tube.centre, tube.tangent, drift.z0
    # s = r - r0 over the tube: (r_c - r0) -+ rho; u = c - z0 - t (r_c - r0) + [-E, E]
    offset = tube.r_c - drift.r0
    offset_rad = inflate(UNIT_ROUNDOFF * abs(offset))
    s = (np.full(n, offset), np.full(n, inflate(tube.rho + offset_rad)))
    cz = plus(c, np.zeros_like(c), -z0, np.zeros_like(c))
    moved = elementwise(t, np.zeros_like(t), np.full(t.size, offset), np.full(t.size, offset_rad))
    u_mid = cz[0] - moved[0]
    u = (u_mid, rounded(u_mid, cz[1] + moved[1] + tube.radius))
    u_x, u_p = (u[0][:n], u[1][:n]), (u[0][n:], u[1][n:])
    t_x, t_p = t[:n], t[n:]
    a1, g1, smooth = tube.balls
    a_box, d_box = (tube.terms[0], tube.terms[1]), (tube.terms[2], tube.terms[3])
    cp_t = product(drift.relation, t_p, abs_a=drift.abs_relation)
    cp_u = product(drift.relation, *u_p, abs_a=drift.abs_relation)
    # d(z) - d(z0) - s j: centred (where mu' has divided differences) and plain
    bracket = plus(*plus(*elementwise(*_times(g1, t_x), *tube.stress),
                         *_negated(elementwise(*drift.g0, *cp_t))), -drift.j, zero)
    centred = plus(*plus(*elementwise(*s, *bracket),
                         *elementwise(*elementwise(*g1, *tube.stress), *u_x)),
                   *_negated(elementwise(*drift.g0, *cp_u)))
    centred = (centred[0], np.where(smooth, centred[1], np.inf))
    plain = plus(*plus(*d_box, *_negated(drift.d0)), *_negated(_times(s, drift.j)))
    chi = _intersection(centred, plain)
    # a(x) - a(x0) - s beta, both ways (a' always has divided differences)
    phi = _intersection(
        plus(*elementwise(*s, *plus(*_times(a1, t_x), -drift.beta, zero)),
             *elementwise(*a1, *u_x)),
        plus(*plus(*a_box, *_negated(drift.a0)), *_negated(_times(s, drift.beta))))
    base = np.diag(jac.k) - pre.ref_diag
    dd = plus(*plus(base, rounded(base, zero), *drift.d0), *chi)
    cp = drift.relation
    psi = plus(*_negated(elementwise(drift.a0[0][:, None], drift.a0[1][:, None], cp,
                                     np.zeros_like(cp))), -ref.b[0], np.zeros_like(cp))
    db = plus(*elementwise(-cp, np.zeros_like(cp), phi[0][:, None], phi[1][:, None]), *psi)
    return LinearIteration(IterationMatrix(pre, dd, db, jac), drift,
                           (float(s[0][0]), float(s[1][0])))


class LinearIteration:
    """M(r) = (I - s Y0 J') M0 + s^2 (Y0 J')^2 over s in [s_mid -+ s_rad] (module docstring),
    applied to vectors only; ``constant`` is M0 = C - Y0 Delta."""

    def __init__(self, constant: IterationMatrix, drift: Drift, s: tuple[float, float]
                 ) -> None:
        self.constant, self.drift = constant, drift
        self.pre = constant.pre
        self.s = s
        self.s_abs = float(inflate(abs(s[0]) + s[1]))

    def apply(self, mid: Vector, rad: Vector | None = None) -> MidRad:
        """Y(r) [mid -+ rad] = Y0 v - s Y0 J' Y0 v enclosed for every s."""
        m1, r1 = self.pre.apply(mid, rad)
        m2, r2 = self.drift.times(m1, r1)
        size = m2.size
        m3, r3 = elementwise(np.full(size, self.s[0]), np.full(size, self.s[1]), m2, r2)
        m4, r4 = self.pre.apply(m3, r3)
        out = m1 - m4
        return out, rounded(out, r1 + r4)

    def abs_times(self, v: Vector) -> Vector:
        """An upper bound of |M(r)| v for every r, v >= 0:
        |M0| v + |Y0| (|s| |J'| |M0| v + s^2 |J'| |Y0| |J'| v)."""
        drift, abs_y, s = self.drift, self.pre.abs_y, self.s_abs
        m0v = self.constant.abs_times(v)
        yjv = upper_product(abs_y, drift.abs_times(v))
        inner = inflate(inflate(s * drift.abs_times(m0v))
                        + inflate(inflate(s * s) * drift.abs_times(yjv)))
        return inflate(m0v + upper_product(abs_y, inner))


def second_derivative(g1: MidRad, a1: MidRad, smooth: NDArray[np.bool_], stress: MidRad,
                      relation: Vector, v: MidRad, q: int) -> MidRad:
    """1/2 F''(Z)[v, v] for v in [v_mid -+ v_rad] (mid, rad): per element 1/2 g'(X) h(P)
    v_x^2 - g(X) v_x (C_p v_p), g = mu' A (``a1``), g' = mu'' A (``g1``, infinite radius where
    the law has no second derivative, ``smooth`` False); the rows of C_t are linear (0)."""
    n = relation.shape[0]
    vx, vp = (v[0][:n], v[1][:n]), (v[0][n:], v[1][n:])
    square = elementwise(*vx, *vx)
    half = elementwise(0.5 * g1[0], 0.5 * g1[1], *stress)
    cross = elementwise(*elementwise(*a1, *vx), *product(relation, *vp))
    top = plus(*elementwise(*half, *square), -cross[0], cross[1])
    top_rad = np.where(smooth, top[1], np.inf)
    return np.concatenate([top[0], np.zeros(q)]), np.concatenate([top_rad, np.zeros(q)])


def residual_enclosure(residual: MidRad, moving: MidRad, moving_box: MidRad, curve_box: MidRad,
                       half_second: MidRad, rho: float) -> MidRad:
    """G(0, r) = F(z~(r), r) over |r - r_c| <= rho for the quadratic predictor z~(r) = c + t d +
    a d^2, d = r - r_c, as the intersection of two enclosures valid per component:

    * mean value: F(c, r_c) + (J(Z) t - e) d + J(Z) a d^2 (``moving_box`` = J(Z) t - e,
      ``curve_box`` = J(Z) a);
    * Taylor with the Lagrange remainder of phi(d) = F(z~(d), r_c + d): F(c, r_c) + (J(c) t - e)
      d + 1/2 phi''(theta) d^2 with 1/2 phi'' = 1/2 F''(Z)[t + 2 a d, t + 2 a d] + J(Z) a
      (``moving`` = J(c) t - e, ``half_second`` = 1/2 F''(Z)[v, v] over those v): third order
      when a = -1/2 J(c)^-1 F''(c)[t, t], where F is twice differentiable (else infinite).
    """
    f_mid, f_rad = residual
    sq = inflate(rho * rho)
    first = inflate(f_rad + inflate(inflate(np.abs(moving_box[0]) + moving_box[1]) * rho)
                    + inflate(inflate(np.abs(curve_box[0]) + curve_box[1]) * sq))
    phi = plus(*half_second, *curve_box)
    mid = f_mid + 0.5 * sq * phi[0]
    second = rounded(mid, f_rad + inflate(inflate(np.abs(moving[0]) + moving[1]) * rho)
                     + inflate(0.5 * sq * inflate(np.abs(phi[0]) + 2.0 * phi[1])))
    second = np.where(np.isfinite(second), second, np.inf)
    return _intersection((mid, second), (f_mid, rounded(f_mid, first)))
