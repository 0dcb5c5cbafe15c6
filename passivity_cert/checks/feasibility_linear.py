"""Mid-rad arithmetic and the linear algebra of the Krawczyk test of ``pressure_feasibility``.

The Jacobian of the equilibrium (:mod:`passivity_cert.checks.feasibility_enclosure`) has the
structure

    J(z) = [[K^or + diag(d(z)), B(z)], [C_t, 0]],   d = mu'(delta_0 + x) A (sigma' - C_p p),
                                                      B = -diag(mu(delta_0 + x) A) C_p,

so an interval matrix J(Z) over a box Z differs from a floating-point Jacobian J_ref only in
its diagonal (n entries), its n x q block B and the radius of C_t:
``Delta = J(Z) - J_ref`` is sparse.  With a preconditioner Y ~ J_ref^-1 and C = fl(I - fl(Y
J_ref)), formed once,

    I - Y J(Z) = (I - Y J_ref) - Y Delta

is enclosed without any further matrix product: every quantity of the Krawczyk test is a
product of an interval matrix with a vector (``|M| v`` and ``M t``), which reduces to products
of ``Y``, ``|Y|``, ``C``, ``|C|`` and ``|J_ref|`` with vectors and of Y with the q columns of
Delta's block.  One (n + q)^3 inverse and one product per preconditioner, instead of two
products per Krawczyk iteration; the preconditioner can serve many segments (any Y gives a
valid Krawczyk operator; a poor one only fails to contract).  Given the unknowns' scales the
inverse is LAPACK's single-precision one (half the cost at n = 2500; kept when C, formed and
bounded in double precision from that binary64 Y, is small on those scales), else the
double-precision one.

Rounding: a product in floating point is bounded a priori, ``|fl(A B) - A B| <= gamma_k |A|
|B|`` (any order, FMA or not), a sum or difference by ``u |fl(a - b)|``, and every bound
computed from nonnegative terms is rounded up (:func:`passivity_cert.verify.rigorous.inflate`
after the relative factor ``1 + 2 gamma_k`` of its own sum), as in ``passivity_cert/verify/``.
The absolute values |Y|, |C|, |J_ref| and |K| of 512 rows and more are kept in single
precision (:func:`absolute`): they only bound radii, whose products then move half the bytes
(a product with a vector is memory-bound) for a looseness of 2 gamma_k in single precision,
with underflow bounded by the least normal single (:func:`upper_product`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from flint import arb
from numpy.typing import NDArray

from passivity_cert.verify.rigorous import UNDERFLOW_FLOOR, UNIT_ROUNDOFF, gamma_bound, inflate

__all__ = ["SINGLE_BOUNDS", "IterationMatrix", "Preconditioner", "PreconditionerSource",
           "StructuredJacobian", "absolute", "ball_mid_rad", "elementwise", "ends",
           "interval_product", "mid_rad", "plus", "product", "rounded", "upper_product"]

Vector = NDArray[np.float64]
SINGLE_BOUNDS = 512
"""Rows and columns from which :func:`absolute` keeps |A| in single precision (its products
bound radii only: half the memory traffic of a product with a vector, a relative looseness
of about 2 gamma_k in single precision, 6e-4 at k = 5000)."""
# single precision: unit roundoff and the least normal number (a bound of every value lost
# to underflow, gradual or flushed to zero, per operation)
_UNIT32 = 2.0 ** -24
_TINY32 = 2.0 ** -126


def rounded(mid: Vector, rad: Vector) -> Vector:
    """The radius of a sum or difference just rounded to ``mid`` (one rounding each)."""
    return inflate(rad + UNIT_ROUNDOFF * np.abs(mid))


def plus(a_mid: Vector, a_rad: Vector, b_mid: Vector, b_rad: Vector
         ) -> tuple[Vector, Vector]:
    """The sum of two mid-rad vectors (one rounding)."""
    mid = a_mid + b_mid
    return mid, rounded(mid, a_rad + b_rad)


def ball_mid_rad(values: Sequence[arb]) -> tuple[Vector, Vector]:
    """Floats (mid, rad) with [mid - rad, mid + rad] containing each ball: the midpoint
    rounded to nearest (off by at most half an ulp, covered by one ulp) and the radius, a
    30-bit number exact in binary64 (normal range), rounded up."""
    mid = np.array([float(v.mid()) for v in values])
    rad = np.array([float(v.rad()) for v in values])
    finite = np.array([v.is_finite() for v in values], dtype=bool)
    rad = np.where(finite, inflate(rad + np.spacing(np.abs(mid))), np.inf)
    return mid, rad


def ends(mid: Vector, rad: Vector) -> tuple[Vector, Vector]:
    """Float ends below and above [mid - rad, mid + rad]."""
    return np.nextafter(mid - rad, -np.inf), np.nextafter(mid + rad, np.inf)


def mid_rad(lo: Vector, hi: Vector) -> tuple[Vector, Vector]:
    """(mid, rad) with [mid - rad, mid + rad] containing [lo, hi]."""
    mid = 0.5 * (lo + hi)
    return mid, inflate(np.maximum(mid - lo, hi - mid))


def absolute(a: Vector) -> Vector:
    """|A| kept for :func:`upper_product` only: rounded to nearest in single precision when A
    is a matrix of at least ``SINGLE_BOUNDS`` rows and columns and every entry fits (the
    rounding is covered there), else exact in binary64."""
    if a.ndim != 2 or min(a.shape) < SINGLE_BOUNDS:
        return np.abs(a)
    with np.errstate(over="ignore"):
        single = np.abs(a, dtype=np.float32)
    return single if np.all(np.isfinite(single)) else np.abs(a)


def upper_product(abs_a: Vector, b: Vector) -> Vector:
    """An upper bound of |A| b for the exact |A| = ``abs_a`` (an :func:`absolute`) and b >= 0
    (a floating-point product of nonnegative terms: relative error gamma_k, underflow at most
    k eta per entry, below the floor of :func:`~passivity_cert.verify.rigorous.inflate`)."""
    if abs_a.dtype == np.float32:
        return _single_upper_product(abs_a, b)
    g = gamma_bound(abs_a.shape[-1] + 2)
    return inflate((abs_a @ b) * (1.0 + 2.0 * g))


def _single_upper_product(abs_a: Vector, b: Vector) -> Vector:
    """:func:`upper_product` with |A| rounded to single precision (``abs_a``).

    b is scaled by 2^-e (exact) into [0, 1) and rounded to single precision, entries below
    the least normal number tau raised to it.  Every entry of |A| or of 2^-e b at least tau
    is then its float times (1 + delta), |delta| <= u (u = 2^-24), and the computed sum of
    the d products is the exact one times (1 + theta), |theta| <= gamma_(d + 2) in single
    precision (Higham, Accuracy and Stability, Lemma 3.1: both roundings of the factors
    included), up to 2 d tau lost to underflow; an entry of |A| below tau contributes at
    most tau 2^-e b_j < tau.  So |A| 2^-e b <= (s + 3 d tau)(1 + 2 gamma), s the float
    result."""
    d = abs_a.shape[-1]
    g = gamma_bound(d + 2, unit=_UNIT32)
    top = float(np.max(b)) if b.size else 0.0
    if not np.isfinite(top):
        return np.full(abs_a.shape[:-1] + b.shape[1:], top)
    exp = int(np.frexp(top)[1])
    single = np.maximum(np.ldexp(b, -exp).astype(np.float32), np.float32(_TINY32))
    s = (abs_a @ single).astype(np.float64)
    return inflate(np.ldexp(inflate((s + 3.0 * d * _TINY32) * (1.0 + 2.0 * g)), exp))


def product(a: Vector, b_mid: Vector, b_rad: Vector | None = None,
            abs_a: Vector | None = None) -> tuple[Vector, Vector]:
    """A b for a float matrix ``a`` and b in [b_mid -+ b_rad]: (mid, rad), rounding bounded:
    |A b - fl(A b_mid)| <= |A| (b_rad + gamma_k |b_mid|) (exactly), computed upwards.
    ``abs_a``: |a| when it is at hand (a dense pass saved)."""
    g = gamma_bound(a.shape[-1] + 2)
    spread = g * np.abs(b_mid) if b_rad is None else b_rad + g * np.abs(b_mid)
    return a @ b_mid, upper_product(np.abs(a) if abs_a is None else abs_a, spread)


def interval_product(a_mid: Vector, a_rad: Vector, b_mid: Vector, b_rad: Vector
                     ) -> tuple[Vector, Vector]:
    """[A] [b] for interval matrix and vector (mid-rad): |a_rad| (|b_mid| + b_rad) added."""
    mid, rad = product(a_mid, b_mid, b_rad)
    return mid, rad + upper_product(a_rad, np.abs(b_mid) + b_rad)


def elementwise(a_mid: Vector, a_rad: Vector, b_mid: Vector, b_rad: Vector
                ) -> tuple[Vector, Vector]:
    """Elementwise product of interval vectors (mid, rad)."""
    mid = a_mid * b_mid
    rad = np.abs(a_mid) * b_rad + a_rad * (np.abs(b_mid) + b_rad)
    return mid, rounded(mid, inflate(rad))


@dataclass(frozen=True)
class StructuredJacobian:
    """An interval matrix [[K + diag(d), B], [C_t, 0]] (module docstring) in parts: ``K`` the
    float stiffness (``abs_k`` = |K|), exact unless ``k_rel`` > 0: then the exact stiffness
    lies within ``k_rel |K|`` of it (a mirror half K_rr +- K_rp rounded once,
    :mod:`passivity_cert.checks.feasibility_mirror`); d, B and C_t as (mid, rad)."""

    k: Vector
    abs_k: Vector
    d: tuple[Vector, Vector]
    b: tuple[Vector, Vector]
    ct: tuple[Vector, Vector]
    k_rel: float = 0.0

    @property
    def n(self) -> int:
        return self.k.shape[0]

    def times(self, v: Vector) -> tuple[Vector, Vector]:
        """J v enclosed for every J of the interval matrix and the float vector v."""
        n = self.n
        x, p = v[:n], v[n:]
        kx_mid, kx_rad = product(self.k, x, abs_a=self.abs_k)
        if self.k_rel:
            kx_rad = inflate(kx_rad + inflate(self.k_rel * upper_product(self.abs_k, np.abs(x))))
        dx_mid, dx_rad = elementwise(*self.d, x, np.zeros_like(x))
        bp_mid, bp_rad = interval_product(*self.b, p, np.zeros_like(p))
        top = kx_mid + dx_mid
        top_rad = rounded(top, kx_rad + dx_rad)
        top_mid = top + bp_mid
        top_rad = rounded(top_mid, top_rad + bp_rad)
        cx_mid, cx_rad = interval_product(*self.ct, x, np.zeros_like(x))
        return np.concatenate([top_mid, cx_mid]), np.concatenate([top_rad, cx_rad])

    def dense(self) -> Vector:
        """The midpoint matrix (floating point; the preconditioner's J_ref)."""
        n, q = self.n, self.b[0].shape[1]
        jac = np.zeros((n + q, n + q))
        jac[:n, :n] = self.k
        jac[np.arange(n), np.arange(n)] += self.d[0]
        jac[:n, n:] = self.b[0]
        jac[n:, :n] = self.ct[0]
        return jac


# Largest scaled row sum max_i (|C| w)_i / w_i of C = I - Y J_ref (w the unknowns' scales)
# accepted from a single-precision inverse; above it Y is made again in double precision.
# (At n = 10,000 the single-precision Y near the fold has 0.016-0.09 and proves the same
# segments: |I - Y J(Z)| is dominated there by Y Delta, not by C.)
SINGLE_PRECISION_ACCEPT = 2.0 ** -3


def _lapack_inverse(jac: Vector, single: bool) -> Vector | None:
    """An approximate inverse of J from LAPACK's LU (``getrf``, ``getri``: 4/3 n^3 flops
    beside the 8/3 n^3 of ``numpy.linalg.inv``'s solve with the identity), in single
    precision (``single``: half the cost) or in double, or None when the factorisation fails
    or the inverse is not finite.  LAPACK factorises (J D)^T = D J^T, the Fortran-order view
    of the C-order J D, in place (no transposing copy), D = diag(2^e) scaling J's columns so
    that the largest entry of each is in [1/2, 1): the rows LAPACK pivots on are balanced,
    and the conversion to single precision cannot overflow.  It is only a preconditioner
    (any Y gives a valid Krawczyk operator: C = I - Y J_ref is formed and bounded in double
    precision from the returned binary64 matrix)."""
    cols = np.maximum(np.max(jac, axis=0), -np.min(jac, axis=0))
    if not np.all((cols > 0) & np.isfinite(cols)):
        return None
    powers = np.ldexp(1.0, -np.frexp(cols)[1])
    lapack = scipy.linalg.lapack
    getrf, getri, lwork = ((lapack.sgetrf, lapack.sgetri, lapack.sgetri_lwork) if single
                           else (lapack.dgetrf, lapack.dgetri, lapack.dgetri_lwork))
    # J D (exact products in binary64), rounded once to single precision when asked
    scaled = np.multiply(jac, powers[None, :], casting="same_kind",
                         out=np.empty(jac.shape, np.float32 if single else np.float64))
    lu, piv, info = getrf(scaled.T, overwrite_a=True)
    if info != 0:
        return None
    work = int(lwork(jac.shape[0])[0])
    inv, info = getri(lu, piv, lwork=work, overwrite_lu=True)
    if info != 0:
        return None
    # getri's ((J D)^T)^-1 read as its transpose is (J D)^-1 = D^-1 J^-1: J^-1 = D (J D)^-1
    y = np.multiply(inv.T, powers[:, None], dtype=np.float64)
    return y if np.all(np.isfinite(y)) else None


def _residual_matrix(y: Vector, jac: Vector) -> Vector:
    """fl(I - fl(Y J)), formed in place (the same floats as ``eye - y @ jac``)."""
    c = y @ jac
    np.negative(c, out=c)
    c[np.diag_indices_from(c)] += 1.0
    return c


class Preconditioner:
    """Y ~ J_ref^-1 for a floating-point Jacobian J_ref (a :class:`StructuredJacobian` with
    zero radii, at the point ``at``) and C = fl(I - fl(Y J_ref)), with |Y|, |C| and |J_ref|.

    ``scale`` (the unknowns' scales, positive): try a single-precision inverse first
    (:func:`_lapack_inverse`) and keep it when max_i (|C| scale)_i / scale_i <=
    ``SINGLE_PRECISION_ACCEPT``; otherwise, and without ``scale``, the double-precision
    inverse.  Raises ``numpy.linalg.LinAlgError`` when J_ref is singular to working precision.
    ``single``: whether Y is the single-precision inverse.
    """

    def __init__(self, ref: StructuredJacobian, at: Vector, scale: Vector | None = None
                 ) -> None:
        jac = ref.dense()
        with np.errstate(over="ignore", invalid="ignore"):
            y = None if scale is None else _lapack_inverse(jac, single=True)
            c = None if y is None else _residual_matrix(y, jac)
            abs_c = None if c is None or not np.all(np.isfinite(c)) else absolute(c)
            if abs_c is None or not float(np.max(upper_product(abs_c, scale) / scale)
                                          ) <= SINGLE_PRECISION_ACCEPT:
                y = c = abs_c = None
            self.single = y is not None
            if y is None:
                y = _lapack_inverse(jac, single=False)
                if y is None:
                    raise np.linalg.LinAlgError("the Jacobian is singular to working "
                                                "precision")
                c = _residual_matrix(y, jac)
        if not np.all(np.isfinite(c)):
            raise np.linalg.LinAlgError("the Jacobian is singular to working precision")
        self.ref, self.at = ref, at
        self.ref_diag = np.diag(jac)[:ref.n].copy()
        self.y, self.abs_y = y, absolute(y)
        self.c, self.abs_c = c, absolute(c) if abs_c is None else abs_c
        self.abs_ref = absolute(jac)
        self.gamma = gamma_bound(jac.shape[0] + 2)

    def made_at(self, z: Vector) -> bool:
        """Whether this Y was made at the point z."""
        return bool(np.array_equal(self.at, z))

    def apply(self, mid: Vector, rad: Vector | None = None) -> tuple[Vector, Vector]:
        """Y [mid -+ rad] enclosed."""
        return product(self.y, mid, rad, abs_a=self.abs_y)

    def solve(self, v: Vector) -> Vector:
        """Y v in floating point (a preconditioner, no bound)."""
        return self.y @ v

    def residual_bound(self, v: Vector, extra: Vector | None = None) -> Vector:
        """An upper bound of |I - Y J_ref| v + |Y| ``extra`` for v, extra >= 0:
        |I - Y J_ref| <= |C| + |(I - Y J_ref) - C|, the rounding of C bounded by gamma |Y|
        |J_ref| (the product), u |C| (the subtraction from I) and N eta per entry; |Y| is
        applied once to the sum of its two vectors (one pass over each matrix)."""
        cv = upper_product(self.abs_c, v)
        inner = self.gamma * upper_product(self.abs_ref, v)
        if extra is not None:
            inner = inner + extra
        return inflate(cv + UNIT_ROUNDOFF * cv + upper_product(self.abs_y, inflate(inner))
                       + UNDERFLOW_FLOOR * float(np.sum(v)))

    def iteration(self, jac: StructuredJacobian) -> IterationMatrix:
        """I - Y J for every J of the interval matrix ``jac`` (same K and C_t midpoint)."""
        ref, n = self.ref, jac.n
        if not np.array_equal(ref.ct[0], jac.ct[0]):
            raise ValueError("the preconditioner's C_t differs from the Jacobian's")
        # diagonal: (K_ii + d) - fl(K_ii + d_ref,i), the float part exactly enclosed
        base = np.diag(jac.k) - self.ref_diag
        dd = base + jac.d[0]
        db = jac.b[0] - ref.b[0]
        return IterationMatrix(self, (dd, rounded(dd, rounded(base, np.zeros(n)) + jac.d[1])),
                               (db, rounded(db, jac.b[1])), jac)


# Fresh preconditioners made in double precision at once after a single-precision inverse was
# refused (near a fold J_ref is badly conditioned and every attempt is refused there: an inverse
# and a product for nothing each); then the single-precision inverse is tried again, and after
# a second refusal in a row twice as many are made in double first (and so on).
REFUSAL_MEMORY = 4


class PreconditionerSource:
    """Fresh preconditioners of one walk (or one mirror half): with the unknowns' ``scale``
    the single-precision inverse is tried first (:class:`Preconditioner`), except for the
    ``REFUSAL_MEMORY`` ones after it was refused (twice as many after each further refusal
    in a row); without, the double-precision inverse.  Which inverse is tried never changes
    what a test proves with the Y it gets."""

    def __init__(self, scale: Vector | None) -> None:
        self.scale, self.made, self.doubles_ahead = scale, 0, 0
        self.memory = REFUSAL_MEMORY

    def fresh(self, ref: StructuredJacobian, at: Vector) -> Preconditioner:
        """A fresh Preconditioner of ``ref`` made at ``at`` (LinAlgError when singular)."""
        single = self.scale is not None and self.doubles_ahead == 0
        self.doubles_ahead = max(self.doubles_ahead - 1, 0)
        pre = Preconditioner(ref, at, self.scale if single else None)
        if single:
            if pre.single:
                self.memory = REFUSAL_MEMORY
            else:
                self.doubles_ahead, self.memory = self.memory, 2 * self.memory
        self.made += 1
        return pre


class IterationMatrix:
    """The interval matrix M = I - Y J(Z) = (I - Y J_ref) - Y Delta (module docstring),
    applied to vectors only: Delta = J(Z) - J_ref given by its diagonal ``dd`` and its n x q
    block ``db`` (mid, rad), the radii of ``jac``'s C_t and stiffness (``k_rel``) added."""

    def __init__(self, pre: Preconditioner, dd: tuple[Vector, Vector],
                 db: tuple[Vector, Vector], jac: StructuredJacobian) -> None:
        n = jac.n
        self.dd, self.db = dd, db
        self.ct_rad = jac.ct[1]
        self.k_rel, self.abs_k = jac.k_rel, jac.abs_k
        self.pre, self.n = pre, n
        # Y Delta's q block columns: Y[:, :n] Delta_B, its bound |fl(Y_x dB)| + gamma |Y_x||dB|
        y_x = pre.y[:, :n]
        self.ydb = y_x @ db[0]
        self.abs_ydb = inflate(np.abs(self.ydb)) + upper_product(
            pre.abs_y[:, :n], gamma_bound(n + 2) * np.abs(db[0]))

    def apply(self, mid: Vector, rad: Vector | None = None) -> tuple[Vector, Vector]:
        """Y [mid -+ rad] enclosed (the preconditioner of M)."""
        return self.pre.apply(mid, rad)

    def _delta_radius(self, v: Vector) -> Vector:
        """An upper bound of |Delta - mid(Delta)| v for v >= 0 (Delta's radii, the stiffness's
        own radius ``k_rel |K|`` included)."""
        n = self.n
        x, p = v[:n], v[n:]
        top = inflate(self.dd[1] * x) + upper_product(self.db[1], p)
        if self.k_rel:
            top = inflate(top + inflate(self.k_rel * upper_product(self.abs_k, x)))
        return np.concatenate([top, upper_product(self.ct_rad, x)])

    def abs_times(self, v: Vector) -> Vector:
        """An upper bound of |M| v over the interval matrix, v >= 0:
        |M| <= |C| + E_C + |Y_x| diag(|dd|) + |Y Delta_B| + |Y| rad(Delta)."""
        pre, n = self.pre, self.n
        x, p = v[:n], v[n:]
        inner = self._delta_radius(v)
        inner[:n] += inflate(np.abs(self.dd[0]) * x)
        total = pre.residual_bound(v, inner) + upper_product(self.abs_ydb, p)
        return inflate(total)
