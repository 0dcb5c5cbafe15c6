"""Positive-definiteness questions on a mirror-symmetric fault, answered on its two halves.

Let P be a fixed-point-free involution of the n elements (the along-strike mirror, R the
representatives and PR their partners).  A matrix X that commutes with P has the blocks
``X[R, R] = X[PR, PR] = X_rr`` and ``X[R, PR] = X[PR, R] = X_rp``, and with the orthogonal
``T = [[I, I], [J, -J]] / sqrt 2``

    T^T X T = diag(X_rr + X_rp, X_rr - X_rp)          (exactly, in real arithmetic),

so the spectrum of X is the union of those of its symmetric and antisymmetric halves of n/2:
a Rump test of each (1/8 of the flops of one of n, 1/4 of the memory) decides ``X > shift``.

For a floating-point matrix A (the value of an enclosure ``|X - A| <= R``), :class:`MirrorSplit`
forms the P-average ``A_P`` (blocks ``(A[R, R] + A[PR, PR]) / 2``, ``(A[R, PR] + A[PR, R]) / 2``;
A itself, without rounding, when A commutes with P exactly, compared bit for bit), bounds
``||A - A_P||_2`` and ``||R||_2`` from above (the larger of the 1- and inf-norms of the
nonnegative bounds, rounded up), and tests each half ``A_rr +- A_rp`` (its rounding enclosed
as a radius) against the shift raised by both norms: by Weyl's inequality

    lambda_min(X) >= min(lambda_min of the exact halves of A_P) - ||A - A_P|| - ||R||.

No property of X is assumed.  A failure's witness is the failing half's eigenvector lifted to
the n elements (``x[R] = v``, ``x[PR] = +-v``) and re-proved on A itself
(:func:`passivity_cert.verify.rigorous.disproof`); the answer's eigenvalue estimate is the
smaller of the halves'.  When the symmetric half fails, the antisymmetric half is not tested
(nor its eigenvector computed) if Rump's test proves its lambda_min above the symmetric half's
estimate by ``SEPARATION ||half||_inf``, far above an eigensolver's error: its test could
change neither the failure nor the estimate.  :func:`mirrored_verifications` makes every
:func:`~passivity_cert.verify.rigorous.verify_positive_definite` and
:func:`~passivity_cert.verify.rigorous.lambda_min_estimate` of an n x n matrix in its block
go through the halves (:func:`symmetric_eigh` for the eigenpairs behind a witness).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from passivity_cert.results import Status
from passivity_cert.verify.low_spectrum import eigenpairs_below
from passivity_cert.verify.rigorous import (
    UNIT_ROUNDOFF,
    PDVerification,
    active_split,
    disproof,
    exactly_symmetric,
    identity_multiple,
    inflate,
    inflate_in_place,
    lambda_min_estimate,
    proved_above,
    split_questions,
    verification_answers,
)

__all__ = ["MirrorSplit", "mirrored_verifications", "symmetric_eigh"]

_U = UNIT_ROUNDOFF / (1 - UNIT_ROUNDOFF)
# Partner rows compared at a time with the representatives' blocks (MirrorSplit.averaged).
_ROWS = 256


def _norm_bound(E: NDArray[np.float64]) -> float:
    """Upper bound of ||E||_2 for a nonnegative E: sqrt(||E||_1 ||E||_inf) <= the larger of
    the two norms, each row / column sum's rounding (gamma_n) bounded."""
    n = E.shape[0]
    largest = max(float(np.max(E.sum(axis=1))), float(np.max(E.sum(axis=0))))
    return float(inflate(largest * (1.0 + 2.0 * n * _U)))


def _rounding(half: NDArray[np.float64]) -> NDArray[np.float64]:
    """``inflate(u |half|)``, the bound of the rounding of a half's sum, in place."""
    bound = np.abs(half)
    bound *= _U
    return inflate_in_place(bound)


# The antisymmetric half is not tested when the symmetric one failed and Rump's test proves
# the antisymmetric half's lambda_min above the symmetric half's estimate by this fraction of
# its inf-norm: some 10^6 times an eigensolver's error (a few n u ||half||, n <= 10^4), so
# that its estimate cannot be the smaller one (module docstring).
SEPARATION = 2.0**-20


def _cannot_change(first: dict[bool, PDVerification], half: NDArray[np.float64]) -> bool:
    """Whether the second half's test cannot change the answer: the first half failed (its
    failure is the answer's, the witness its eigenvector) and ``lambda_min(half)`` exceeds
    the first half's estimate by :data:`SEPARATION` ``||half||_inf``, proved."""
    failed = first[False]                       # a failure is the same for both refinements
    estimate = failed.eigenvalue_estimate
    if failed.passed or not math.isfinite(estimate) or not exactly_symmetric(half):
        return False
    margin = SEPARATION * float(np.max(np.sum(np.abs(half), axis=1)))
    return math.isfinite(margin) and proved_above(half, estimate + margin)


def _up(x: float) -> float:
    return x if x == 0.0 else float(np.nextafter(x, np.inf))


@dataclass(frozen=True)
class MirrorSplit:
    """The mirror P of n elements: ``representatives`` R (ascending) and ``partners`` P R.

    Build with :meth:`from_partner`.  ``grid`` is ``(nz, nx)`` when P is the along-strike
    mirror of an nx x nz grid (element ``ix + iz nx`` <-> ``nx - 1 - ix + iz nx``, nx even):
    the blocks are then strided slices (cheaper than gathers), else None.
    """

    representatives: NDArray[np.intp]
    partners: NDArray[np.intp]
    grid: tuple[int, int] | None = None

    @classmethod
    def from_partner(cls, partner: ArrayLike) -> MirrorSplit:
        """From the permutation ``partner`` (an involution without fixed points)."""
        p = np.asarray(partner, dtype=np.intp)
        idx = np.arange(p.size)
        if (p.ndim != 1 or p.size < 2 or p.size % 2 or not np.array_equal(np.sort(p), idx)
                or np.any(p == idx) or not np.array_equal(p[p], idx)):
            raise ValueError("expected an involution of the elements without fixed points")
        rep = np.flatnonzero(idx < p)
        nx = int(p[0]) + 1
        grid = ((p.size // nx, nx) if nx % 2 == 0 and p.size % nx == 0 and np.array_equal(
            p, idx.reshape(-1, nx)[:, ::-1].ravel()) else None)
        return cls(rep, p[rep], grid)

    @property
    def n(self) -> int:
        """Number of elements."""
        return 2 * self.representatives.size

    def blocks(self, A: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """``(A[R, R], A[R, PR], A[PR, R], A[PR, PR])`` (copies of n/2 x n/2)."""
        r, p = self.representatives, self.partners
        return (A[np.ix_(r, r)], A[np.ix_(r, p)], A[np.ix_(p, r)], A[np.ix_(p, p)])

    def averaged(self, A: NDArray[np.float64]
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """``(X_rr, X_rp, d)``: the blocks of the P-average of A and an upper bound d of
        ``||A - A_P||_2`` (0 when A commutes with P exactly: then the blocks are A's, the
        partners' rows compared with them in blocks, without copies of the other two)."""
        r, p = self.representatives, self.partners
        if self.grid is None:
            rr, rp = A[np.ix_(r, r)], A[np.ix_(r, p)]
            commutes = all(np.array_equal(rows[:, p], rr[i:i + _ROWS])
                           and np.array_equal(rows[:, r], rp[i:i + _ROWS])
                           for i, rows in ((i, A[p[i:i + _ROWS]])
                                           for i in range(0, r.size, _ROWS)))
        else:
            nz, nx = self.grid
            h, m = nx // 2, self.n // 2
            grid = A.reshape(nz, nx, nz, nx)
            flip = slice(nx - 1, h - 1, -1)                  # ix -> nx - 1 - ix for ix < h
            rr = grid[:, :h, :, :h].reshape(m, m)
            rp = grid[:, :h, :, flip].reshape(m, m)
            rr4, rp4 = rr.reshape(nz, h, nz, h), rp.reshape(nz, h, nz, h)
            commutes = all(np.array_equal(grid[z, flip, :, flip], rr4[z])
                           and np.array_equal(grid[z, flip, :, :h], rp4[z]) for z in range(nz))
        if commutes:
            return rr, rp, 0.0
        pr, pp = A[np.ix_(p, r)], A[np.ix_(p, p)]
        avg_rr, avg_rp = 0.5 * (rr + pp), 0.5 * (rp + pr)
        deviation = np.block([[inflate(np.abs(rr - avg_rr)), inflate(np.abs(rp - avg_rp))],
                              [inflate(np.abs(pr - avg_rp)), inflate(np.abs(pp - avg_rr))]])
        return avg_rr, avg_rp, _norm_bound(deviation)

    def halves(self, A: NDArray[np.float64],
               averaged: tuple[NDArray[np.float64], NDArray[np.float64], float] | None = None,
               *, radius: bool = True
               ) -> tuple[tuple[NDArray[np.float64], NDArray[np.float64] | None], ...]:
        """((A_S, radius_S), (A_A, radius_A)) of the P-average of A (``averaged``: that of
        :meth:`averaged` when known): ``X_rr + X_rp`` and ``X_rr - X_rp`` rounded, each with
        the entrywise bound of its rounding (None: exact, when X_rp = 0, or not asked for
        with ``radius=False``)."""
        rr, rp, _ = self.averaged(A) if averaged is None else averaged
        if not np.any(rp):
            return (rr, None), (rr, None)
        return tuple((half, _rounding(half) if radius else None) for half in (rr + rp, rr - rp))

    def lift(self, v: NDArray[np.float64], antisymmetric: bool) -> NDArray[np.float64]:
        """The n-vector x with x[R] = v, x[PR] = v (or -v)."""
        x = np.empty(self.n)
        x[self.representatives] = v
        x[self.partners] = -v if antisymmetric else v
        return x

    def verify(self, A: ArrayLike, *, shift: float = 0.0, radius: ArrayLike | None = None,
               symmetrize: bool = False, refine: bool = True
               ) -> dict[bool, PDVerification] | None:
        """``verify_positive_definite`` of an n x n matrix through its halves (module
        docstring), answered like :func:`~passivity_cert.verify.rigorous.verification_answers`
        for ``refine`` and ``refine=False``; None for any other shape or a matrix that is not
        finite (the plain test answers those)."""
        arr = np.asarray(A, dtype=float) if not np.iscomplexobj(A) else None
        if arr is None or arr.shape != (self.n, self.n) or not np.all(np.isfinite(arr)):
            return None
        rad = None if radius is None else np.asarray(radius, dtype=float)
        if rad is not None and (rad.shape != arr.shape or not np.all(rad >= 0)
                                or not np.all(np.isfinite(rad))):
            return None
        if not symmetrize and not exactly_symmetric(arr):
            return None
        averaged = self.averaged(arr)
        deviation = averaged[2]
        rho = 0.0 if rad is None else _norm_bound(rad)
        extra = _up(deviation + rho)
        raised = _up(shift + extra)
        halves = self.halves(arr, averaged)
        del averaged
        answers: list[dict[bool, PDVerification]] = []
        with split_questions(None):
            for half, half_radius in halves:
                if answers and half is halves[0][0] and half_radius is halves[0][1]:
                    answers.append(answers[0])         # X_rp = 0: both halves are X_rr
                elif not (answers and _cannot_change(answers[0], half)):
                    answers.append(verification_answers(half, shift=raised, radius=half_radius,
                                                        symmetrize=symmetrize, refine=refine))
        commuting = ("exactly P-commuting" if deviation == 0
                     else f"P-average, deviation <= {deviation:.3g}")
        how = (f"mirror splitting into symmetric and antisymmetric halves of {self.n // 2} "
               f"({commuting}, radius norm {rho:.3g}); each: ")
        lifted: dict[int, dict | None] = {}
        return {flag: self._answer([a[flag] for a in answers], shift, extra, how, arr, rad,
                                   lifted)
                for flag in (False, True) if all(flag in a for a in answers)}

    def _answer(self, results: list[PDVerification], shift: float, extra: float, how: str,
                arr: NDArray[np.float64], rad: NDArray[np.float64] | None,
                lifted: dict[int, dict | None]) -> PDVerification:
        """The whole matrix's answer from its halves' ``results`` (``lifted``: the failing
        half's witness re-proved on A, shared by the refined and unrefined answers)."""
        how += results[0].method
        estimate = min(r.eigenvalue_estimate for r in results)
        if all(r.passed for r in results):
            low = min(r.lower_bound for r in results)
            lower = max(shift, float(np.nextafter(low - extra, -np.inf)) if extra else low)
            return PDVerification(Status.PASS, lower, shift, how,
                                  f"lambda_min > {lower:.6g} proved on both halves (shift "
                                  f"{shift:.6g})", estimate,
                                  max(r.rump_c for r in results),
                                  extra + max(r.radius_norm for r in results))
        k = next(i for i, r in enumerate(results) if not r.passed)
        failed = results[k]
        if k not in lifted:
            lifted[k] = None if failed.witness is None else disproof(
                arr, rad, shift,
                self.lift(np.asarray(failed.witness["eigenvector"], dtype=float), k == 1))
        name = ("symmetric", "antisymmetric")[k]
        return dataclasses.replace(failed, shift=shift, method=how, witness=lifted[k],
                                   eigenvalue_estimate=estimate,
                                   reason=f"{name} half: {failed.reason}")

    def estimate(self, A: NDArray[np.float64], mass: NDArray[np.float64] | None = None,
                 below: float = 0.0) -> float | None:
        """``lambda_min_estimate`` of an n x n (A, mass) through the halves of their
        P-averages (an estimate; None for any other shape)."""
        if np.shape(A) != (self.n, self.n) or (mass is not None
                                                 and np.shape(mass) != (self.n, self.n)):
            return None
        masses = ((None, None) if mass is None
                  else tuple(h for h, _ in self.halves(mass, radius=False)))
        with split_questions(None):
            return min(lambda_min_estimate(half, half_mass, below) for (half, _), half_mass
                       in zip(self.halves(A, radius=False), masses, strict=True))


def _eigh_below(A: NDArray[np.float64], mass: NDArray[np.float64] | None,
                upper: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``scipy.linalg.eigh(A, mass, subset_by_value=(-inf, upper))``; for no mass or ``mass =
    m I`` the standard problem of A instead (``nu = lambda / m``, ``phi = v / sqrt(m)``,
    mass-normalised: the same pairs up to rounding) by
    :func:`~passivity_cert.verify.low_spectrum.eigenpairs_below`, without the generalised
    reduction (Cholesky factorisation and two-sided triangular solve) and, above its dense
    limit, without the tridiagonal reduction."""
    m = 1.0 if mass is None else identity_multiple(mass)
    if m is None:
        return scipy.linalg.eigh(A, mass, subset_by_value=(-np.inf, upper))
    lam, v = eigenpairs_below(A, upper * m)
    return (lam, v) if mass is None else (lam / m, v / math.sqrt(m))


def symmetric_eigh(A: NDArray[np.float64], mass: NDArray[np.float64] | None = None, *,
                   upper: float = 0.0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eigenpairs ``A phi = nu mass phi`` with ``nu <= upper`` (``scipy.linalg.eigh``,
    ``subset_by_value``), through the mirror halves inside :func:`mirrored_verifications`
    (eigenvectors lifted to the n elements, mass-normalised as eigh's); an estimate."""
    split = active_split()
    if not isinstance(split, MirrorSplit) or np.shape(A) != (split.n, split.n):
        return _eigh_below(A, mass, upper)
    values, vectors = [], []
    masses = ((None, None) if mass is None
              else tuple(h for h, _ in split.halves(mass, radius=False)))
    halves = split.halves(A, radius=False)
    for k, ((half, _), half_mass) in enumerate(zip(halves, masses, strict=True)):
        nu, phi = _eigh_below(half, half_mass, upper)
        values.append(nu)
        vectors.extend(split.lift(phi[:, j], k == 1) / math.sqrt(2.0)
                       for j in range(nu.size))
    nu = np.concatenate(values)
    order = np.argsort(nu, kind="stable")
    phi = np.column_stack(vectors)[:, order] if vectors else np.zeros((split.n, 0))
    return nu[order], phi


@contextmanager
def mirrored_verifications(partner: ArrayLike) -> Iterator[MirrorSplit]:
    """Within the block every positive-definiteness question on an n x n matrix (and every
    eigenvalue estimate behind one) is answered on the mirror halves of ``partner``."""
    split = MirrorSplit.from_partner(partner)
    with split_questions(split):
        yield split
