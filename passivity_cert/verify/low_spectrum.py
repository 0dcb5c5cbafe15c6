"""The lowest eigenpairs of a symmetric matrix without a dense eigendecomposition.

A dense ``scipy.linalg.eigh`` reduces the whole matrix to tridiagonal form (``4/3 N^3``
flops, 15 s at N = 5000 on one thread) even when only the few eigenpairs at the bottom are
wanted: the negative directions of a stiffness, the smallest eigenpair behind a failed
positive-definiteness test.  Above ``DENSE_EIGENVALUE_LIMIT`` rows :func:`lowest_eigenpairs`
finds the k lowest instead by

* ``RITZ_STEPS`` Lanczos steps on A itself (fully reorthogonalised): the smallest Ritz
  value ``theta >= lambda_min`` (Courant-Fischer), close to it when the bottom of the
  spectrum is separated;
* a shift ``sigma = theta - delta`` (``delta = SHIFT_OFFSET |theta|``, raised until it
  works) whose LAPACK Cholesky factorisation of ``A - sigma I`` succeeds, so that sigma lies
  below the spectrum (of the floating-point matrix, to rounding);
* Lanczos on ``(A - sigma I)^-1`` through that factorisation (shift-invert): the eigenvalues
  nearest sigma, all above it, are the k lowest, and they converge in a few iterations.

:func:`eigenpairs_below` counts the eigenvalues below a value first, by the inertia of a
symmetric indefinite factorisation ``A - upper I = L D L^T`` (LAPACK ``dsytrf``,
Bunch-Kaufman; Sylvester's law: the negative eigenvalues of D's 1 x 1 and 2 x 2 blocks), and
asks for that many.  Each eigenvalue is returned as the Rayleigh quotient ``v^T A v`` of its
unit Ritz vector (its error the square of the residual, below the rounding of forming the
quotient: as good as a dense solver's ``O(N u ||A||)``).  An estimate, never a proof: every
verdict is Rump's test (:mod:`passivity_cert.verify.rigorous`).  The dense solver answers
small matrices (the same numbers as before this module), a singular or failed
factorisation, Ritz values that disagree with the inertia, and more than
``LOW_SPECTRUM_LIMIT`` eigenvalues.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
import scipy.sparse.linalg
from numpy.typing import NDArray

__all__ = [
    "DENSE_EIGENVALUE_LIMIT",
    "LANCZOS_ITERATIONS",
    "LANCZOS_TOLERANCE",
    "LOW_SPECTRUM_LIMIT",
    "eigenpairs_below",
    "lowest_eigenpair",
]

# Above this dimension eigenvalue estimates come from Lanczos iterations (shift-invert through
# a factorisation) instead of a dense eigensolver (O(N^3) with a large constant).
DENSE_EIGENVALUE_LIMIT = 400
LANCZOS_TOLERANCE = 1e-12
LANCZOS_ITERATIONS = 300
# Most eigenpairs found by Lanczos; more go to the dense solver.
LOW_SPECTRUM_LIMIT = 32
# Krylov dimension of the first Ritz value; the shift's distance below it (relative,
# multiplied by 16 after a failed factorisation, at most SHIFT_TRIES times); the restarts of
# the shift-invert Lanczos before the dense solver takes over.
RITZ_STEPS = 60
SHIFT_OFFSET = 0.01
SHIFT_TRIES = 4
SHIFTED_ITERATIONS = 20


def eigenpairs_below(A: NDArray[np.float64], upper: float = 0.0
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eigenpairs ``A phi = nu phi`` of the symmetric A with ``nu < upper``, ascending, unit
    eigenvectors; an estimate.

    Up to ``DENSE_EIGENVALUE_LIMIT`` rows (and whenever the route of the module docstring
    cannot answer) ``scipy.linalg.eigh(A, subset_by_value=(-inf, upper))``.
    """
    found = None
    if A.shape[0] > DENSE_EIGENVALUE_LIMIT:
        count = _count_below(A, upper)
        if count == 0:
            return np.zeros(0), np.zeros((A.shape[0], 0))
        if count is not None and count <= LOW_SPECTRUM_LIMIT:
            found = lowest_pairs(A, count)
            if found is not None and not np.all(found[0] < upper):
                found = None                 # the Ritz values disagree with the inertia
    return found if found is not None else scipy.linalg.eigh(
        A, subset_by_value=(-np.inf, upper))


def lowest_eigenpair(A: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
    """The smallest eigenvalue of the symmetric ``A`` and a unit eigenvector; an estimate.

    Above ``DENSE_EIGENVALUE_LIMIT`` rows by the route of the module docstring, else (or
    when it cannot answer) ``scipy.linalg.eigh(A, subset_by_index=[0, 0])``.
    """
    found = lowest_pairs(A, 1) if A.shape[0] > DENSE_EIGENVALUE_LIMIT else None
    w, V = found if found is not None else scipy.linalg.eigh(A, subset_by_index=[0, 0])
    return float(w[0]), V[:, 0]


def lowest_pairs(A: NDArray[np.float64], k: int
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """The k lowest eigenpairs of the symmetric A by the route of the module docstring
    (Rayleigh quotients ascending, unit vectors); None when it cannot answer."""
    n = A.shape[0]
    start = np.random.default_rng(0).standard_normal(n)
    theta = _lowest_ritz_value(A, start)
    if not math.isfinite(theta):
        return None
    delta = SHIFT_OFFSET * (abs(theta) or float(np.max(np.abs(np.diag(A)))) or 1.0)
    for _ in range(SHIFT_TRIES):
        sigma = theta - delta
        try:
            factor = scipy.linalg.cho_factor(_minus_identity(A, sigma), overwrite_a=True,
                                             check_finite=False)
            break
        except np.linalg.LinAlgError:
            delta *= 16.0
    else:
        return None
    inverse = scipy.sparse.linalg.LinearOperator(
        A.shape, matvec=lambda x: scipy.linalg.cho_solve(factor, x, check_finite=False),
        dtype=float)
    try:
        _, V = scipy.sparse.linalg.eigsh(A, k=k, sigma=sigma, which="LM", OPinv=inverse,
                                         v0=start, tol=LANCZOS_TOLERANCE,
                                         maxiter=SHIFTED_ITERATIONS)
    except scipy.sparse.linalg.ArpackError:
        return None
    V = V / np.linalg.norm(V, axis=0)
    nu = np.einsum("ij,ij->j", V, A @ V)
    order = np.argsort(nu, kind="stable")
    return nu[order], V[:, order]


def _lowest_ritz_value(A: NDArray[np.float64], start: NDArray[np.float64]) -> float:
    """The smallest Ritz value of A on the Krylov space of ``RITZ_STEPS`` products from
    ``start`` (orthonormalised twice against the earlier vectors): at least lambda_min (up to
    rounding; Courant-Fischer), close to it when the bottom of the spectrum is separated."""
    steps = min(RITZ_STEPS, A.shape[0])
    Q = np.zeros((steps, A.shape[0]))
    W = np.zeros_like(Q)
    q = start / np.linalg.norm(start)
    for j in range(steps):
        Q[j] = q
        W[j] = A @ q
        w = W[j] - Q[:j + 1].T @ (Q[:j + 1] @ W[j])
        w -= Q[:j + 1].T @ (Q[:j + 1] @ w)
        size = float(np.linalg.norm(w))
        if not size > 0:
            steps = j + 1
            break
        q = w / size
    H = Q[:steps] @ W[:steps].T
    return float(np.linalg.eigvalsh(0.5 * (H + H.T))[0])


def _minus_identity(A: NDArray[np.float64], s: float) -> NDArray[np.float64]:
    """``A - s I`` (a new array; the diagonal only changed)."""
    B = np.array(A, dtype=float)
    B[np.diag_indices_from(B)] -= s
    return B


def _count_below(A: NDArray[np.float64], upper: float) -> int | None:
    """The number of eigenvalues of A below ``upper``: the inertia of ``A - upper I = L D L^T``
    (``dsytrf``, the negative eigenvalues of D's blocks); None when the factorisation fails
    or D is singular (a zero pivot or 2 x 2 block)."""
    B = _minus_identity(A, upper)
    n = B.shape[0]
    lwork = int(scipy.linalg.lapack.dsytrf_lwork(n, lower=1)[0])
    ldu, ipiv, info = scipy.linalg.lapack.dsytrf(B.T, lower=1, lwork=max(lwork, n),
                                                 overwrite_a=1)
    if info != 0:
        return None
    d = np.diag(ldu)
    negatives, k = 0, 0
    while k < n:
        if ipiv[k] > 0:                          # a 1 x 1 block
            if not (d[k] != 0 and math.isfinite(d[k])):
                return None
            negatives += d[k] < 0
            k += 1
            continue
        a, b, c = d[k], ldu[k + 1, k], d[k + 1]  # a 2 x 2 block (lower: D(k+1, k))
        det = a * c - b * b
        if not (det != 0 and math.isfinite(det)):
            return None
        negatives += 1 if det < 0 else (2 if a + c < 0 else 0)
        k += 2
    return int(negatives)
