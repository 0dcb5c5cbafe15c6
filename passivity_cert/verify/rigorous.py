"""Rigorous positive-definiteness verification in floating point.

The core is Rump's test (S. M. Rump, "Verification of positive definiteness", BIT Numer. Math.
46 (2006) 433-452, Corollary 2.4): for a symmetric floating-point matrix ``B`` with nonnegative
diagonal, if the floating-point Cholesky decomposition of ``B~`` (``B`` with its diagonal lowered
by at least ``c``) runs to completion, then ``B`` is positive definite, provided

    c >= gamma_{2(N+1)}/2 * tr(B) + 4 eta N (2(N+1) + max_i B_ii),

``gamma_k = k u / (1 - k u)``, ``u = 2^-53`` (unit roundoff of binary64), ``eta = 2^-1074`` (the
smallest subnormal, covering underflow) and ``N`` the dimension.  This is the constant of the
formally verified version of Corollary 2.4 (P. Roux, "Formal proofs of rounding error bounds",
J. Autom. Reasoning 57 (2016), Coq library ValidSDP).  We use the slightly larger

    c = gamma_{2(N+2)}/2 * tr(B) + 8 eta N (2(N+2) + max_i B_ii),

which dominates both Roux's constant and the one INTLAB's ``isspd`` uses
(``sum_i (t_i + 3) u B_ii + 6 N (N + max B_ii) eta``), and round it upwards.

Everything else is reduced to that test by exact operations or by bounds that are rounded up:

* ``lambda_min(A) > s`` is tested on ``B = A - s I`` with the diagonal rounded downwards
  (``B <= A - s I`` in the Loewner order, so ``B > 0`` implies ``A - s I > 0``);
* a power-of-two diagonal scaling ``D B D`` (van der Sluis) is exact and a congruence;
* an enclosure ``|X - A| <= E`` (entrywise) of the exact matrix ``X`` costs a shift by an upper
  bound of ``rho(E) >= ||X - A||_2`` (Perron-Frobenius);
* the Lyapunov matrix ``S = -(A^T P + P A + 2 alpha P)`` is formed in floating point together
  with an entrywise bound of its rounding error (``|fl(x^T y) - x^T y| <= gamma_N |x|^T |y| + 2 N
  eta`` for any summation order, with or without FMA), see :func:`lyapunov_matrix`.

The Cholesky factorisation is the row-oriented algorithm written out here (each entry a sum of
products in some order, a subtraction and a true division / square root), so that the
hypotheses of Rump's theorem hold literally, not a LAPACK routine whose inner kernels may
multiply by a reciprocal of the pivot.  It is blocked: the part of each sum that involves the
rows of earlier panels is one matrix product per panel (BLAS level 3, as fast as LAPACK's
``potrf``: 0.5 s at N = 2500 against 2.4 s row by row), the rest a dot product.  The sums run
through BLAS (any summation order and parenthesisation, possibly FMA), which Rump's statement
covers; Roux's formal proof fixes the textbook order.

Eigenvalue estimates (which shift to try, never a proof) come from Lanczos iterations on a
shift-invert operator above ``DENSE_EIGENVALUE_LIMIT`` (:func:`lambda_min_estimate`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse.linalg
from numpy.typing import ArrayLike, NDArray

from passivity_cert.results import Status
from passivity_cert.verify.low_spectrum import (
    DENSE_EIGENVALUE_LIMIT,
    LANCZOS_ITERATIONS,
    LANCZOS_TOLERANCE,
    lowest_eigenpair,
)
from passivity_cert.verify.memory import remembered_answer

__all__ = [
    "UNDERFLOW_FLOOR",
    "EnclosedMatrix",
    "LyapunovVerification",
    "PDVerification",
    "active_split",
    "disproof",
    "exactly_symmetric",
    "floating_cholesky_succeeds",
    "gamma_bound",
    "identity_multiple",
    "inflate",
    "inflate_in_place",
    "lambda_min_estimate",
    "lyapunov_matrix",
    "proved_above",
    "rump_constant",
    "spectral_radius_bound",
    "split_questions",
    "verification_answers",
    "verify_lyapunov_decay",
    "verify_positive_definite",
]

UNIT_ROUNDOFF = 2.0 ** -53
ETA = 2.0 ** -1074
# One normal number above every underflow term of the bounds below (each a multiple k n eta
# with k n < 2^60); adding it instead of the eta terms keeps the bound arithmetic out of the
# (slow) subnormal range.
UNDERFLOW_FLOOR = 2.0 ** -1000
# Relative inflation applied to every bound computed in floating point.  Each bound below is a
# formula of at most a few dozen roundings, whose relative error is < 2^-47, so multiplying by
# 1 + 2^-40 (and adding a few eta for underflow) makes the computed value an upper bound.
_INFLATE = 1.0 + 2.0 ** -40


def gamma_bound(k: int, unit: float = UNIT_ROUNDOFF) -> float:
    """``gamma_k = k u / (1 - k u)``: relative error bound of a k-term floating-point sum
    (``unit``: the unit roundoff u, binary64's unless given)."""
    ku = k * unit
    if not 2 * ku < 1:
        raise ValueError(f"dimension {k} too large for the rounding-error bounds")
    return ku / (1.0 - ku)


def inflate(x: float | NDArray[np.float64]) -> Any:
    """An upper bound of a nonnegative quantity computed in floating point with at most a few
    dozen roundings (relative inflation 2^-40 plus 4 eta for underflow)."""
    return x * _INFLATE + UNDERFLOW_FLOOR


def inflate_in_place(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`inflate` of an array, on the array itself (the same roundings, no temporary)."""
    x *= _INFLATE
    x += UNDERFLOW_FLOOR
    return x


@dataclass(frozen=True)
class EnclosedMatrix:
    """A floating-point matrix ``value`` and an entrywise bound ``radius`` such that the exact
    matrix ``X`` meant by it satisfies ``|X - value| <= radius``."""

    value: NDArray[np.float64]
    radius: NDArray[np.float64]


@dataclass(frozen=True)
class PDVerification:
    """Outcome of a rigorous test ``lambda_min(X) > shift`` for the exact symmetric matrix ``X``.

    Attributes
    ----------
    status : Status
        ``PASS`` only when ``lambda_min(X) > shift`` is proved.
    lower_bound : float
        A certified lower bound on ``lambda_min(X)`` (``lambda_min(X) > lower_bound``): the
        largest shift for which the test succeeded; ``nan`` when nothing was proved.
    shift : float
        The requested shift.
    method : str
        How the verdict was reached.
    reason : str
        One sentence explaining the verdict.
    eigenvalue_estimate : float
        Floating-point estimate of ``lambda_min`` of the floating-point matrix (nan if not
        computed).
    rump_c : float
        Rump's constant ``c`` at the last factorisation tried.
    radius_norm : float
        Upper bound of ``||X - A||_2`` from the enclosure radius (0 for an exact matrix).
    witness : dict or None
        On failure: ``eigenvector`` and ``rayleigh_quotient`` of the smallest eigenvalue of the
        floating-point matrix, and ``disproved`` (True when ``v^T (X - shift I) v <= 0`` is proved
        for every matrix of the enclosure, i.e. the matrix is certainly not ``> shift``).
    """

    status: Status
    lower_bound: float
    shift: float
    method: str
    reason: str
    eigenvalue_estimate: float = math.nan
    rump_c: float = math.nan
    radius_norm: float = 0.0
    witness: dict[str, Any] | None = field(default=None, repr=False)

    @property
    def passed(self) -> bool:
        return self.status is Status.PASS


def rump_constant(diagonal: NDArray[np.float64]) -> float:
    """Rump's shift ``c`` (module docstring) for a matrix with this nonnegative diagonal.

    Parameters
    ----------
    diagonal : ndarray
        The diagonal of the symmetric floating-point matrix to be factorised.

    Returns
    -------
    float
        An upper bound of ``gamma_{2(N+2)}/2 tr(B) + 8 eta N (2(N+2) + max B_ii)``.
    """
    n = diagonal.shape[0]
    try:
        trace = inflate(math.fsum(diagonal.tolist()))
    except OverflowError:
        return math.inf
    maxdiag = float(np.max(diagonal))
    underflow = 8 * ETA * n * (2 * (n + 2) + maxdiag)
    return float(inflate(gamma_bound(2 * (n + 2)) / 2 * trace + underflow))


# Rows of R per panel of the blocked Cholesky (the earlier rows' part of the panel's sums is
# one matrix product; within a panel the rows follow the textbook algorithm).
CHOLESKY_BLOCK = 64


def floating_cholesky_succeeds(B: NDArray[np.float64], overwrite: bool = False) -> bool:
    """Run the floating-point Cholesky factorisation ``B = R^T R`` and report success.

    Row ``j`` of ``R``: ``r_jj = sqrt(b_jj - sum_k r_kj^2)`` and
    ``r_ji = (b_ji - sum_k r_kj r_ki) / r_jj``, each sum evaluated in some order, then a true
    division / square root.  Blocked (left-looking) for speed: for a panel of
    ``CHOLESKY_BLOCK`` rows, the part ``sum_{k < panel} r_kj r_ki`` of every sum is subtracted
    at once by one matrix product, the rest within the panel row by row.  That is one
    particular order of evaluating ``b_ji - sum_k r_kj r_ki`` (a partial sum subtracted, then
    the remaining terms), which Rump's theorem allows: it rests on Higham's Lemma 8.4, valid
    for any order of evaluation, with or without FMA.  Success means every radicand was
    positive (the hypothesis "runs to completion" of Rump's theorem) and every entry of R
    finite.  ``overwrite``: B (a float64 array) may be used as the work space.

    A diagonal B (every off-diagonal entry +-0) is decided without the loops: every sum is
    then a sum of zeros, so the algorithm computes ``r_jj = sqrt(b_jj)`` and zeros, and it
    succeeds exactly when every ``b_jj`` is positive and finite.
    """
    n = B.shape[0]
    diagonal = np.diag(B)
    if np.count_nonzero(B) == np.count_nonzero(diagonal):
        return bool(np.all(diagonal > 0.0) and np.all(np.isfinite(diagonal)))
    # row j becomes row j of R (columns >= j)
    W = B if overwrite and B.dtype == np.float64 else np.array(B, dtype=float)
    for k0 in range(0, n, CHOLESKY_BLOCK):
        k1 = min(k0 + CHOLESKY_BLOCK, n)
        if k0:
            above = W[:k0, k0:]              # rows of R computed so far, columns >= k0
            W[k0:k1, k0:] -= above[:, :k1 - k0].T @ above
        for j in range(k0, k1):
            col = W[k0:j, j]
            radicand = W[j, j] - col @ col
            if not radicand > 0.0:
                return False
            r = math.sqrt(radicand)
            W[j, j] = r
            if j + 1 < n:
                W[j, j + 1:] = (W[j, j + 1:] - col @ W[k0:j, j + 1:]) / r
        # the panel's rows of R are final (later panels change only rows >= k1)
        if not (np.all(np.isfinite(np.triu(W[k0:k1, k0:k1])))
                and np.all(np.isfinite(W[k0:k1, k1:]))):
            return False
    return True


def lambda_min_estimate(A: NDArray[np.float64], mass: NDArray[np.float64] | None = None,
                        below: float = 0.0) -> float:
    """Floating-point estimate of the smallest eigenvalue of ``A`` (symmetric), or of the
    pencil ``(A, mass)`` with ``mass`` symmetric positive definite (never a proof).

    Above ``DENSE_EIGENVALUE_LIMIT`` rows, by Lanczos on ``(A - below mass)^-1`` (shift-invert
    through one LAPACK Cholesky factorisation; ``below`` must lie below the smallest
    eigenvalue, which a Rump test has shown when this is called), else by a dense symmetric
    eigensolver; the dense solver also when the factorisation or Lanczos fails.

    Raises
    ------
    numpy.linalg.LinAlgError
        When ``mass`` is not positive definite (its Cholesky factorisation fails).
    """
    split = _SPLIT.get()
    if split is not None:
        answer = split.estimate(A, mass, below)
        if answer is not None:
            return answer
    if A.shape[0] > DENSE_EIGENVALUE_LIMIT:
        # LinAlgError when M is not positive definite, as below (a diagonal M with positive
        # finite entries is: its factorisation cannot fail)
        if mass is not None and not _positive_diagonal(mass):
            scipy.linalg.cho_factor(mass, check_finite=False)
        theta = _shift_invert_estimate(A, mass, below)
        if theta is not None:
            return theta
    return _dense_estimate(A, mass)


def _dense_estimate(A: NDArray[np.float64], mass: NDArray[np.float64] | None) -> float:
    return float(scipy.linalg.eigh(A, mass, eigvals_only=True, subset_by_index=[0, 0])[0])


def _shift_invert_estimate(A: NDArray[np.float64], mass: NDArray[np.float64] | None,
                           below: float) -> float | None:
    """The Lanczos estimate of :func:`lambda_min_estimate` (mass positive definite); None
    when the factorisation of ``A - below mass`` or Lanczos fails."""
    try:
        factor = _cholesky_factor(_minus_multiple(A, below, mass))
        inverse = scipy.sparse.linalg.LinearOperator(
            A.shape, matvec=lambda x: scipy.linalg.cho_solve(factor, x, check_finite=False),
            dtype=float)
        theta = scipy.sparse.linalg.eigsh(A, k=1, M=mass, sigma=below, which="LM",
                                          OPinv=inverse, return_eigenvectors=False,
                                          v0=np.random.default_rng(0).standard_normal(
                                              A.shape[0]),
                                          tol=LANCZOS_TOLERANCE, maxiter=LANCZOS_ITERATIONS)
        return float(theta[0])
    except (np.linalg.LinAlgError, scipy.sparse.linalg.ArpackError):
        return None


def identity_multiple(M: NDArray[np.float64]) -> float | None:
    """m when ``M = m I`` with m positive and finite (every off-diagonal entry +-0), else
    None (no n x n temporary)."""
    d = np.diag(M)
    if d.size == 0 or np.count_nonzero(M) != np.count_nonzero(d):
        return None
    m = float(d[0])
    return m if m > 0 and math.isfinite(m) and bool(np.all(d == m)) else None


def _positive_diagonal(M: NDArray[np.float64]) -> bool:
    """Whether M is diagonal (every off-diagonal entry +-0) with positive finite entries."""
    d = np.diag(M)
    return bool(np.count_nonzero(M) == np.count_nonzero(d) and np.all(d > 0.0)
                and np.all(np.isfinite(d)))


def _cholesky_factor(B: NDArray[np.float64]) -> tuple[NDArray[np.float64], bool]:
    """``scipy.linalg.cho_factor(B)`` (B is overwritten); a diagonal B with positive finite
    entries and no -0 is factorised without LAPACK, to the same array: the square roots on
    the diagonal and +0 elsewhere (LAPACK's products, updates and divisions of +0 are +0),
    in LAPACK's column order (its transpose: the solves then read it without a copy)."""
    if _positive_diagonal(B) and not np.any(np.signbit(B)):
        diagonal = np.diag_indices_from(B)
        B[diagonal] = np.sqrt(B[diagonal])
        return B.T, False
    return scipy.linalg.cho_factor(B, overwrite_a=True, check_finite=False)


def _minus_multiple(A: NDArray[np.float64], below: float,
                    mass: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """``A - below * mass`` (mass None: the identity, ``A - below * np.eye(n)`` entry for entry,
    off the diagonal ``a_ij - below * 0``, without forming the identity)."""
    if mass is not None:
        return A - below * mass
    B = A - below * 0.0
    B[np.diag_indices_from(B)] = np.diag(A) - below
    return B


def spectral_radius_bound(E: NDArray[np.float64]) -> float:
    """Upper bound of the spectral radius of a nonnegative matrix (min of the 1- and inf-norm).

    For symmetric ``D`` with ``|D| <= E`` entrywise, ``||D||_2 = rho(D) <= rho(|D|) <= rho(E)``.
    """
    if E.size == 0 or not np.any(E):
        return 0.0
    n = E.shape[0]
    factor = 1.0 / (1.0 - gamma_bound(n))
    rows = float(np.max(E.sum(axis=1)))
    cols = float(np.max(E.sum(axis=0)))
    return float(inflate(min(rows, cols) * factor))


# Side of the square tiles in which :func:`exactly_symmetric` compares a matrix with its
# transpose (two tiles of 2 MB: cache-sized reads, no n x n temporary).
_SYMMETRY_TILE = 512


def exactly_symmetric(A: NDArray[Any]) -> bool:
    """``np.array_equal(A, A.T)`` for a matrix (a NaN is never equal), tile by tile: 10 times
    faster at n = 10,000 than the whole comparison, which reads ``A.T`` across the rows and
    writes an n x n boolean array."""
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        return bool(np.array_equal(A, A.T))
    n, t = A.shape[0], _SYMMETRY_TILE
    return all(np.array_equal(A[i:i + t, j:j + t], A[j:j + t, i:i + t].T)
               for i in range(0, n, t) for j in range(i, n, t))


def _sum_up(s: float, rho: float) -> float:
    """An upper bound of ``s + rho`` (the float sum may round down, which would prove
    ``lambda_min(X) > fl(s + rho) - rho``, slightly less than ``s``)."""
    return s if rho == 0.0 else float(np.nextafter(s + rho, np.inf))


def _shifted(A: NDArray[np.float64], s: float) -> NDArray[np.float64]:
    """``A - s I`` with the diagonal rounded downwards (so the result is <= A - s I)."""
    B = A.copy()
    if s != 0.0:
        # fl(a - s) is within one ulp of a - s, so its predecessor is below a - s.
        B[np.diag_indices_from(B)] = np.nextafter(np.diag(A) - s, -np.inf)
    return B


# Rows scaled at a time by :func:`_power_of_two_scaling`.
_SCALING_ROWS = 256


def _power_of_two_scaling(B: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Exact van der Sluis scaling ``D B D`` with powers of two (diagonal of the result in
    [1/4, 1]), or None when some product would leave the normal range (and so be rounded).

    Scaling also keeps huge or tiny matrices away from overflow in Rump's constant and from the
    underflow floor of the bounds, which would otherwise reject them.  When every 2^(e_i + e_j)
    is a normal number the scaling is one product b_ij 2^(e_i + e_j) per entry (exact unless
    the result leaves the normal range: then the test below rejects it, as ``ldexp``'s).
    """
    d = np.diag(B)
    if not np.all((d > 0) & np.isfinite(d)):
        return None
    exps = -np.ceil(0.5 * np.log2(d)).astype(np.int64)
    tiny = np.finfo(float).tiny
    if 2 * int(exps.max()) <= 1023 and 2 * int(exps.min()) >= -1022:
        factors = np.ldexp(1.0, exps)
        S = np.empty_like(B, dtype=float)
        for i in range(0, B.shape[0], _SCALING_ROWS):       # row blocks: no n x n temporary
            rows = slice(i, i + _SCALING_ROWS)
            block = np.multiply(np.multiply.outer(factors[rows], factors), B[rows],
                                out=S[rows])    # 2^(e_i + e_j) exact: normal powers of two
            size = np.abs(block)
            exact = (size >= tiny) & (size <= np.finfo(float).max)
            if not np.all(exact):
                exact |= B[rows] == 0                        # 0 * 2^k = 0 exactly
                if not np.all(exact):
                    return None
        return S
    S = np.ldexp(B, exps[:, None] + exps[None, :])      # exact unless under- or overflow
    inexact = ((S != 0) & (np.abs(S) < tiny)) | ((S == 0) & (B != 0)) | ~np.isfinite(S)
    return None if np.any(inexact) else S


def _rump_test(B: NDArray[np.float64]) -> tuple[bool, float, bool]:
    """Rump's test on ``B`` (overwritten): returns (proved B > 0, c used, scaled)."""
    if np.any(np.diag(B) <= 0):
        return False, math.nan, False
    scaled = _power_of_two_scaling(B)
    use = B if scaled is None else scaled
    c = rump_constant(np.diag(use))
    diag = np.diag(use) - c
    use[np.diag_indices_from(use)] = np.nextafter(diag, -np.inf)
    return floating_cholesky_succeeds(use, overwrite=True), c, scaled is not None


def proved_above(A: NDArray[np.float64], t: float) -> bool:
    """Whether Rump's test proves ``lambda_min(A) > t`` for the finite, exactly symmetric
    floating-point matrix A itself."""
    return _rump_test(_shifted(A, t))[0]


def _witness(A: NDArray[np.float64], radius: NDArray[np.float64] | None,
             shift: float) -> tuple[float, dict[str, Any]]:
    """Smallest eigenpair of ``A`` (:func:`~passivity_cert.verify.low_spectrum.
    lowest_eigenpair`, an estimate) and whether it rigorously disproves ``X > shift``."""
    lam, v = lowest_eigenpair(A)
    return lam, disproof(A, radius, shift, v)


def disproof(A: NDArray[np.float64], radius: NDArray[np.float64] | None, shift: float,
             v: NDArray[np.float64]) -> dict[str, Any]:
    """The witness of a failed test: the direction ``v`` (scaled to max |v_i| = 1), its
    Rayleigh quotient in ``A`` and whether ``v^T (X - shift I) v < 0`` is proved for every
    ``X`` with ``|X - A| <= radius`` (``disproved``: the matrix is certainly not > shift).

    ``A`` need not be symmetric: the quadratic form is that of its symmetric part.
    """
    v = v / np.max(np.abs(v))
    av = np.abs(v)
    rq = float(v @ A @ v)
    vv = float(v @ v)
    n = A.shape[0]
    # fl(v^T A v) is two nested n-term dot products (gamma_2n), then fl(shift vv) (gamma_n for
    # vv, one product) and the subtraction: gamma_{2n+4} covers all of them; the final
    # addition of err cannot change the sign of a negative result (rounding is monotone).
    err = gamma_bound(2 * n + 4) * (av @ np.abs(A) @ av + abs(shift) * vv)
    if radius is not None:
        err += av @ radius @ av
    upper = rq - shift * vv + float(inflate(err))
    return {"eigenvector": v, "rayleigh_quotient": rq / vv, "disproved": bool(upper < 0.0)}


def _validate(A: ArrayLike, name: str) -> NDArray[np.float64]:
    if np.iscomplexobj(A):
        raise ValueError(f"{name}: expected a real matrix, got complex entries")
    arr = np.asarray(A, dtype=float)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or arr.shape[0] == 0:
        raise ValueError(f"{name}: expected a non-empty square matrix, got shape {arr.shape}")
    return arr


_SPLIT: ContextVar[Any] = ContextVar("matrix_split", default=None)
"""A splitting that answers the questions on matrices it reduces exactly (None: none); set by
:func:`passivity_cert.verify.mirror.mirrored_verifications`.  Its ``verify(A, shift=,
radius=, symmetrize=, refine=)`` returns the answers of :func:`verification_answers` or None
(not its size), its ``estimate(A, mass, below)`` a float or None."""


def active_split() -> Any:
    """The splitting :func:`split_questions` set (None outside its block)."""
    return _SPLIT.get()


@contextmanager
def split_questions(split: Any) -> Iterator[None]:
    """Within the block :func:`verify_positive_definite` and :func:`lambda_min_estimate` ask
    ``split`` first (:data:`_SPLIT`)."""
    token = _SPLIT.set(split)
    try:
        yield
    finally:
        _SPLIT.reset(token)


def verify_positive_definite(A: ArrayLike, *, shift: float = 0.0,
                             radius: ArrayLike | None = None, symmetrize: bool = False,
                             refine: bool = True) -> PDVerification:
    """Prove ``lambda_min(X) > shift`` for the exact symmetric matrix ``X`` meant by ``A``.

    Parameters
    ----------
    A : array_like
        Square floating-point matrix.  It must be exactly symmetric unless ``symmetrize``.
    shift : float
        Prove ``X - shift I > 0``.
    radius : array_like or None
        Entrywise bound with ``|X - A| <= radius``; None means ``X = A`` exactly.
    symmetrize : bool
        Verify the symmetric part ``(A + A^T)/2`` (which defines the same quadratic form) instead
        of requiring exact symmetry; its rounding error is added to the radius.
    refine : bool
        After a successful test, try larger shifts (from an eigenvalue estimate) to report a
        tighter certified lower bound on ``lambda_min``.

    Returns
    -------
    PDVerification
        Inside :func:`~passivity_cert.verify.memory.shared_verifications` a repeated
        question on read-only matrices gets the same object (and a refined one leaves the
        unrefined answer: its first test, or the pass at the shift its refined test implies).
    """
    arr = np.asarray(A) if isinstance(A, np.ndarray) else None
    rad = np.asarray(radius) if isinstance(radius, np.ndarray) else None
    if arr is None or (radius is not None and rad is None):
        return _answers(A, shift, radius, symmetrize, refine)[refine]
    return remembered_answer((arr, rad), (float(shift), symmetrize), refine,
                             lambda: _answers(arr, shift, rad, symmetrize, refine))


def _answers(A: ArrayLike, shift: float, radius: ArrayLike | None, symmetrize: bool,
             refine: bool) -> dict[bool, PDVerification]:
    """:func:`verification_answers`, through the splitting of :func:`split_questions` when
    it answers."""
    split = _SPLIT.get()
    if split is not None:
        answers = split.verify(A, shift=shift, radius=radius, symmetrize=symmetrize,
                               refine=refine)
        if answers is not None:
            return answers
    return verification_answers(A, shift=shift, radius=radius, symmetrize=symmetrize,
                                refine=refine)


def verification_answers(A: ArrayLike, *, shift: float = 0.0,
                         radius: ArrayLike | None = None, symmetrize: bool = False,
                         refine: bool = True) -> dict[bool, PDVerification]:
    """The test of :func:`verify_positive_definite` on ``A`` itself (no memory, no
    splitting), answered for ``refine`` and for ``refine=False``: ``{flag: answer}``.

    The unrefined answer is the refined one's first test (a failure, or the pass at
    ``shift``), so a refined run decides it on the way; ``True`` is missing only for an
    unrefined pass (its refinement was not run).  Above ``DENSE_EIGENVALUE_LIMIT`` rows a
    refined run tries the refined shifts first (after the Lanczos estimate, whose
    factorisation of ``A - (shift - rho) I`` must succeed): a pass at ``t > shift`` proves
    ``lambda_min > shift`` too, and the test at ``shift`` is not run (one Cholesky
    factorisation fewer); otherwise that test runs as for an unrefined question.
    """
    A = _validate(A, "matrix")
    n = A.shape[0]
    if not np.all(np.isfinite(A)):
        bad = np.argwhere(~np.isfinite(A))[0].tolist()
        return _either(PDVerification(Status.FAIL, math.nan, shift, "input check",
                                      f"matrix has a NaN or inf entry at index {bad}"))
    if not math.isfinite(shift):
        raise ValueError(f"shift: expected a finite number, got {shift}")
    rad = None if radius is None else np.asarray(radius, dtype=float)
    if rad is not None and (rad.shape != A.shape or np.any(~(rad >= 0)) or
                            not np.all(np.isfinite(rad))):
        return _either(PDVerification(Status.FAIL, math.nan, shift, "input check",
                                      "radius must be a finite nonnegative matrix of the same "
                                      "shape"))
    if not exactly_symmetric(A):
        if not symmetrize:
            diff = np.abs(A - A.T)
            i, j = np.unravel_index(int(np.argmax(diff)), diff.shape)
            return _either(PDVerification(
                Status.FAIL, math.nan, shift, "input check",
                f"matrix is not exactly symmetric (|A[{i},{j}] - A[{j},{i}]| = "
                f"{diff[i, j]:.3g}); pass symmetrize=True to verify the symmetric part"))
        H = (A + A.T) / 2
        H = np.triu(H) + np.triu(H, 1).T
        sym_err = inflate(UNIT_ROUNDOFF * np.abs(H))
        rad = sym_err if rad is None else inflate((rad + rad.T) / 2 + sym_err)
        A = H
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(rad))):
            return _either(PDVerification(
                Status.FAIL, math.nan, shift, "input check",
                "overflow: the symmetric part (A + A^T)/2 or its rounding bound has an inf or "
                "NaN entry (A + A^T overflows in floating point)"))
    elif rad is not None and not exactly_symmetric(rad):
        rad = np.minimum(rad, rad.T)          # X is symmetric: both bounds hold for X_ij
    rho = spectral_radius_bound(rad) if rad is not None else 0.0
    label = "symmetric part, " if symmetrize else ""

    if n == 1 and rho == 0.0:
        a = float(A[0, 0])
        ok = a > shift
        below = max(shift, float(np.nextafter(a, -np.inf)))     # lambda = a > below
        return _either(PDVerification(
            Status.PASS if ok else Status.FAIL, below if ok else math.nan, shift,
            "1x1: exact comparison", f"the single entry {a:.6g} "
            f"{'>' if ok else '<='} shift {shift:.6g}", a, 0.0, 0.0,
            None if ok else {"eigenvector": np.ones(1), "rayleigh_quotient": a,
                             "disproved": not ok}))

    # above the dense limit a refined test tries the refined shifts first: one that passes
    # proves lambda_min > t > shift, the test at the shift too; the estimate's factorisation
    # of A - (shift - rho) I failing sends it to that test first (as an unrefined one)
    large = refine and n > DENSE_EIGENVALUE_LIMIT
    lam = _shift_invert_estimate(A, None, shift - rho) if large else None
    refined = None if lam is None else _refined_shift(A, shift, rho, lam)
    if refined is not None:
        lower, c, scaled = refined
        how = _rump_method(label, scaled, c, rho)
        return {False: PDVerification(Status.PASS, shift, shift, how,
                                      f"lambda_min > {shift:.6g} proved (shift {shift:.6g}, "
                                      f"by the test at {lower:.6g})", math.nan, c, rho),
                True: PDVerification(Status.PASS, lower, shift, how,
                                     f"lambda_min > {lower:.6g} proved (shift {shift:.6g})",
                                     lam, c, rho)}
    ok, c, scaled = _rump_test(_shifted(A, _sum_up(shift, rho)))
    how = _rump_method(label, scaled, c, rho)
    if not ok:
        lam, witness = _witness(A, rad, shift)
        reason = (f"floating-point Cholesky of A - (shift + radius + c) I did not run to "
                  f"completion; lambda_min estimate {lam:.6g}")
        if witness["disproved"]:
            reason += "; the eigenvector proves the matrix is not > shift"
        return _either(PDVerification(Status.FAIL, math.nan, shift, how, reason, lam, c, rho,
                                      witness))
    unrefined = PDVerification(Status.PASS, shift, shift, how,
                               f"lambda_min > {shift:.6g} proved (shift {shift:.6g})",
                               math.nan, c, rho)
    if not refine:
        return {False: unrefined}
    lower = shift
    if lam is None:                   # (a failed factorisation above the limit: the dense one)
        lam = _dense_estimate(A, None) if large else lambda_min_estimate(A, below=shift - rho)
        refined = _refined_shift(A, shift, rho, lam)
        if refined is not None:
            lower, c, _ = refined
    return {False: unrefined,
            True: PDVerification(Status.PASS, lower, shift, how,
                                 f"lambda_min > {lower:.6g} proved (shift {shift:.6g})", lam,
                                 c, rho)}


def _rump_method(label: str, scaled: bool, c: float, rho: float) -> str:
    return (f"Rump's Cholesky test ({label}{'power-of-two scaled, ' if scaled else ''}"
            f"c = {c:.3g}, radius norm {rho:.3g})")


def _refined_shift(A: NDArray[np.float64], shift: float, rho: float,
                   lam: float) -> tuple[float, float, bool] | None:
    """The first of the shifts ``t = shift + frac (lam - rho - shift)`` (frac = 1 - 1e-6,
    1 - 1e-3, 0.9, 0.5) above ``shift`` that Rump's test proves (``lambda_min(X) > t``):
    ``(t, c, scaled)``; None when none is."""
    gap = lam - rho - shift
    for frac in (1 - 1e-6, 1 - 1e-3, 0.9, 0.5):
        t = shift + frac * gap
        if not t > shift:
            continue
        ok_t, c_t, scaled_t = _rump_test(_shifted(A, _sum_up(t, rho)))
        if ok_t:
            return t, c_t, scaled_t
    return None


def _either(answer: PDVerification) -> dict[bool, PDVerification]:
    """An answer that does not depend on ``refine`` (a failure or an exact 1 x 1 test)."""
    return {False: answer, True: answer}


def lyapunov_matrix(A: ArrayLike, P: ArrayLike, alpha: float,
                    A_radius: ArrayLike | None = None) -> EnclosedMatrix:
    """``S = -(A^T P + P A + 2 alpha P)`` in floating point with a rigorous entrywise error bound.

    Parameters
    ----------
    A : array_like
        Square matrix (N x N).
    P : array_like
        Exactly symmetric matrix (N x N).
    alpha : float
        Decay rate.
    A_radius : array_like or None
        Entrywise bound on the uncertainty of ``A`` itself (``|A_exact - A| <= A_radius``), e.g.
        the rounding of its own formation; its effect ``|dA^T P + P dA|`` is added.

    Returns
    -------
    EnclosedMatrix
        ``value`` exactly symmetric, ``radius`` with ``|S_exact - value| <= radius``.
    """
    A = _validate(A, "A")
    P = _validate(P, "P")
    if A.shape != P.shape:
        raise ValueError(f"A and P must have the same shape, got {A.shape} and {P.shape}")
    if not np.array_equal(P, P.T, equal_nan=True):    # NaN: S is NaN and fails the test
        raise ValueError("P must be exactly symmetric")
    if not math.isfinite(alpha):
        raise ValueError(f"alpha: expected a finite number, got {alpha}")
    n = A.shape[0]
    absP = np.abs(P)
    G = A.T @ P                                   # fl(A^T P); P A = (A^T P)^T exactly
    T = G + G.T
    W = (2.0 * alpha) * P
    V = T + W
    S = -V                                        # exactly symmetric: fl(a + b) = fl(b + a)
    g = gamma_bound(n)
    F = np.abs(A).T @ absP                         # fl(|A|^T |P|) >= (1 - g)|A|^T|P| - n eta
    E1 = inflate(g / (1 - g) * F)                   # + O(n eta), covered by the floor
    u = UNIT_ROUNDOFF / (1 - UNIT_ROUNDOFF)
    radius = E1 + E1.T + u * (np.abs(V) + np.abs(T) + np.abs(W))
    if A_radius is not None:
        Ar = np.asarray(A_radius, dtype=float)
        if Ar.shape != A.shape or np.any(~(Ar >= 0)):
            raise ValueError("A_radius must be a nonnegative matrix of the shape of A")
        D = Ar.T @ absP
        radius = radius + inflate((D + D.T) / (1 - g))
    return EnclosedMatrix(S, inflate(radius))


@dataclass(frozen=True)
class LyapunovVerification:
    """Rigorous verification of ``P > 0`` and ``A^T P + P A + 2 alpha P < 0``.

    When both pass, every eigenvalue of the exact ``A`` has real part ``< -alpha`` and
    ``||e(t)||_P <= exp(-alpha t) ||e(0)||_P`` for ``e' = A e``.
    """

    status: Status
    alpha: float
    P_test: PDVerification
    S_test: PDVerification

    @property
    def passed(self) -> bool:
        return self.status is Status.PASS


def verify_lyapunov_decay(A: ArrayLike, P: ArrayLike, alpha: float, *,
                          A_radius: ArrayLike | None = None,
                          refine: bool = False) -> LyapunovVerification:
    """Prove ``P > 0`` and ``-(A^T P + P A + 2 alpha P) > 0`` for the exact matrices.

    Parameters
    ----------
    A, P : array_like
        The system matrix and the Lyapunov candidate (made exactly symmetric here by copying its
        upper triangle, which changes nothing for an exactly symmetric input).
    alpha : float
        The decay rate to certify.
    A_radius : array_like or None
        Entrywise uncertainty of ``A`` (see :func:`lyapunov_matrix`).
    refine : bool
        Passed to :func:`verify_positive_definite`.
    """
    P = _validate(P, "P")
    P = np.triu(P) + np.triu(P, 1).T
    p_test = verify_positive_definite(P, refine=refine)
    S = lyapunov_matrix(A, P, alpha, A_radius)
    s_test = verify_positive_definite(S.value, radius=S.radius, refine=refine)
    ok = p_test.passed and s_test.passed
    return LyapunovVerification(Status.PASS if ok else Status.FAIL, alpha, p_test, s_test)
