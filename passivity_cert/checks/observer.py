"""The high-gain observer of the appendix: error matrix, observability and its certified decay.

Observer (eq. observer), nominal model ``K0 = M0^{-1} K0^or``, ``H0 = M0^{-1} H0^or``, output
``y_m = C_m x3``.  The linear part of the estimation-error dynamics ``x~ = x - x^`` in
``(x~2, x~3)`` is

    A~(lambda) = [[0, I - lambda1 L1 C_m], [-K0, -H0 - lambda2 L2 C_m]] = A0 - Lambda L C,

``A0 = [[0, I], [-K0, -H0]]``, ``C = [0, C_m]``, ``L = [L1; L2]``, ``Lambda = diag(lambda1 I,
lambda2 I)``, ``lambda1 = 1/epsilon``, ``lambda2 = 1/epsilon^2``.  The appendix prints A~ without
the factors (``lambda = 1``); the ISS argument needs the matrix that actually governs the error,
with the factors.  :func:`check_observer_hurwitz` certifies that one (``high_gain=True``) and
reports the appendix's matrix as well.  See ``docs/observer.md``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse
from numpy.typing import NDArray

from passivity_cert.model.parameters import ParameterSet
from passivity_cert.results import Check, Margin, Status
from passivity_cert.verify.decay import DecayCertificate, certify_decay
from passivity_cert.verify.memory import shared_answer
from passivity_cert.verify.rigorous import (
    UNDERFLOW_FLOOR,
    UNIT_ROUNDOFF,
    EnclosedMatrix,
    PDVerification,
    gamma_bound,
    inflate,
    inflate_in_place,
    verify_positive_definite,
)

__all__ = [
    "OVERFLOW_MESSAGE",
    "DampingTest",
    "UnobservableModes",
    "certify_dissipation",
    "check_observer_hurwitz",
    "damping_test",
    "divided_by_mass",
    "estimate_damping",
    "estimate_mechanics",
    "estimate_stiffness",
    "failed_check",
    "injection_enclosure",
    "low_rank_product",
    "nominal_model",
    "observer_error_enclosure",
    "observer_error_matrix",
    "observer_system_matrix",
    "output_matrix",
    "scaled_gains",
    "system_eigen",
    "unobservable_modes",
]

CHECK_ID = "observer_hurwitz"
# A mode is unobservable when ||C v|| <= PBH_TOLERANCE ||C|| ||v|| for its eigenvector v.
PBH_TOLERANCE = 1e-8
# The nominal model counts as classically damped (one orthogonal basis diagonalises both mass-
# scaled K0^or and H0^or) when the off-diagonal part of H0^or in the eigenbasis of K0^or is
# below MODAL_TOLERANCE * n * u * ||H0^or||_2 (mass-scaled): a perturbation of the size of a
# dense eigensolver's backward error.
MODAL_TOLERANCE = 8.0
# Eigenvalues this close (relative to max(||A||_F, 1)) are treated as one repeated eigenvalue.
REPEATED_EIGENVALUE_TOLERANCE = 1e-9
# Relative singular-value threshold for the dimension of a repeated eigenvalue's eigenspace.
EIGENSPACE_RANK_TOLERANCE = 1e-6
NO_MARGIN = Margin(-math.inf, -math.inf, "1/s")
OVERFLOW_MESSAGE = ("the nominal model M0^{-1} K0^or, M0^{-1} H0^or overflows in floating point "
                    "(an entry is inf or NaN); nothing to certify")
# Observable eigenvector bases worse conditioned than this use the orthonormal Kalman form.
MODAL_CONDITION_LIMIT = 1e6
# Above this many states the check tries the error-energy certificate (n x n Cholesky tests)
# before any dense Schur form (O(N^3) with a large constant; 725 s at N = 5000), and skips the
# eigendecomposition behind the unobservable-mode report.
DENSE_SPECTRUM_LIMIT = 1600
# Largest state dimension 2n for the dense routes (Lyapunov LMI, Schur forms of 2n x 2n):
# above it a check the error energy did not decide is not available at that size.
DENSE_DECAY_LIMIT = 5000


def divided_by_mass(params: ParameterSet, K: NDArray[np.float64]) -> EnclosedMatrix:
    """``M0^{-1} K`` with a rigorous entrywise error radius (M0: the nominal mass).

    A diagonal ``M0`` is divided out entry by entry (one rounding each).  A full ``M0`` goes
    through a linear solve whose error is bounded by ``||M0^{-1}||_2 ||M0 X - K||_2`` with
    ``lambda_min(M0)`` certified by Rump's test; when that fails the radius is infinite.
    """
    M0 = np.asarray(params.nominal_mass, dtype=float)
    K = np.asarray(K, dtype=float)
    if _diagonal(M0):
        with np.errstate(over="ignore", divide="ignore"):    # reported by the check
            X = K / np.diag(M0)[:, None]
        return EnclosedMatrix(X, inflate_in_place(_scaled_abs(X, UNIT_ROUNDOFF
                                                              / (1 - UNIT_ROUNDOFF))))
    X = np.linalg.solve(M0, K)
    return EnclosedMatrix(X, np.full(K.shape, _solve_error_bound(M0, K, X)))


def _diagonal(M: NDArray[np.float64]) -> bool:
    """Whether every nonzero of M is on its diagonal (no n x n temporary)."""
    return np.count_nonzero(M) == np.count_nonzero(np.diag(M))


def _nominal_finite(params: ParameterSet) -> bool:
    """Whether ``M0^{-1} K0^or`` and ``M0^{-1} H0^or`` are finite (values only, one at a
    time: the radii of :func:`nominal_model` are not formed)."""
    M0 = np.asarray(params.nominal_mass, dtype=float)
    for K in (params.nominal_stiffness, params.nominal_viscosity):
        if _diagonal(M0):
            with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
                finite = np.all(np.isfinite(np.asarray(K, dtype=float) / np.diag(M0)[:, None]))
        else:
            finite = np.all(np.isfinite(divided_by_mass(params, K).value))
        if not finite:
            return False
    return True


def nominal_model(params: ParameterSet) -> tuple[EnclosedMatrix, EnclosedMatrix]:
    """``K0 = M0^{-1} K0^or`` and ``H0 = M0^{-1} H0^or`` with rigorous entrywise error radii
    (:func:`divided_by_mass`)."""
    return (divided_by_mass(params, params.nominal_stiffness),
            divided_by_mass(params, params.nominal_viscosity))


def _solve_error_bound(M: NDArray[np.float64], K: NDArray[np.float64],
                       X: NDArray[np.float64]) -> float:
    """Upper bound of ``||X - M^{-1} K||_2`` (every entry is bounded by it)."""
    pd = verify_positive_definite(M, symmetrize=not np.array_equal(M, M.T))
    if not pd.passed or not pd.lower_bound > 0:
        return math.inf
    n = M.shape[0]
    R = M @ X - K
    g = gamma_bound(n + 1)
    Rrad = inflate(np.abs(R) + g / (1 - g) * (np.abs(M) @ np.abs(X) + np.abs(K)))
    norm = math.sqrt(float(inflate(Rrad.sum(axis=0).max() * Rrad.sum(axis=1).max())))
    return float(inflate(norm / pd.lower_bound * (1 + 2 * g)))


def observer_system_matrix(params: ParameterSet) -> NDArray[np.float64]:
    """``A0 = [[0, I], [-K0, -H0]]``, the error matrix with ``L = 0``."""
    K0, H0 = nominal_model(params)
    n = params.n
    return np.block([[np.zeros((n, n)), np.eye(n)], [-K0.value, -H0.value]])


def output_matrix(params: ParameterSet) -> NDArray[np.float64]:
    """``C = [0, C_m]``: only x3 (the slip rate) is measured (Section 6)."""
    return np.hstack([np.zeros((params.m, params.n)), np.asarray(params.output, dtype=float)])


def _gains(params: ParameterSet, L1: NDArray[np.float64] | None,
           L2: NDArray[np.float64] | None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    L1 = params.L1 if L1 is None else L1
    L2 = params.L2 if L2 is None else L2
    missing = [name for name, g in (("L1", L1), ("L2", L2)) if g is None]
    if missing:
        raise ValueError(f"observer.{missing[0]}: no observer gain given")
    out = []
    for name, g in (("L1", L1), ("L2", L2)):
        arr = np.asarray(g, dtype=float)
        if arr.shape != (params.n, params.m) or not np.all(np.isfinite(arr)):
            raise ValueError(f"observer.{name}: expected a finite {params.n}x{params.m} "
                             f"matrix, got shape {arr.shape}")
        out.append(arr)
    return out[0], out[1]


def scaled_gains(params: ParameterSet, L1: NDArray[np.float64] | None,
                 L2: NDArray[np.float64] | None, high_gain: bool
                 ) -> tuple[EnclosedMatrix, EnclosedMatrix]:
    """``G1 = lambda1 L1`` and ``G2 = lambda2 L2`` (``high_gain``) or ``(L1, L2)``, n x m, with
    the rounding of the division by epsilon enclosed (L/eps: one rounding, L/eps/eps: two)."""
    L1, L2 = _gains(params, L1, L2)
    if not high_gain:
        return EnclosedMatrix(L1, np.zeros_like(L1)), EnclosedMatrix(L2, np.zeros_like(L2))
    u = UNIT_ROUNDOFF / (1 - UNIT_ROUNDOFF)
    eps = params.epsilon
    with np.errstate(over="ignore"):          # an overflow is reported by the check
        G1, G2 = L1 / eps, (L2 / eps) / eps
    return (EnclosedMatrix(G1, u * np.abs(G1) + UNDERFLOW_FLOOR),
            EnclosedMatrix(G2, 3 * u * np.abs(G2) + UNDERFLOW_FLOOR))


def low_rank_product(left: NDArray[np.float64] | None, gain: EnclosedMatrix,
                     output: NDArray[np.float64]) -> EnclosedMatrix:
    """``left @ G @ C_m`` (``left`` None: ``G @ C_m``) as (n x m)(m x n), O(n^2 m), with the
    rounding of both products and the radius of G enclosed."""
    u = UNIT_ROUNDOFF / (1 - UNIT_ROUNDOFF)
    G, rG = gain.value, gain.radius
    if left is not None:
        P = left @ G
        abs_left = np.abs(left)
        rG = (gamma_bound(left.shape[1]) * (abs_left @ np.abs(G)) + abs_left @ rG
              + u * np.abs(P))
        del abs_left
        G = P
    Q = G @ output
    abs_output = np.abs(output)
    # rQ = gamma |G||C_m| + rG |C_m| + u |Q|, accumulated in place (one n x n temporary)
    rQ = np.abs(G) @ abs_output
    rQ *= gamma_bound(output.shape[0] + 1)
    rQ += rG @ abs_output
    rQ += _scaled_abs(Q, u)
    return EnclosedMatrix(Q, rQ)


def _scaled_abs(x: NDArray[np.float64], factor: float) -> NDArray[np.float64]:
    """``factor * |x|`` (one new array)."""
    out = np.abs(x)
    out *= factor
    return out


def injection_enclosure(params: ParameterSet, L1: NDArray[np.float64] | None,
                        L2: NDArray[np.float64] | None, high_gain: bool
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                                   NDArray[np.float64]]:
    """``G1 C_m``, its error bound, ``G2 C_m``, its error bound (:func:`scaled_gains`,
    :func:`low_rank_product`)."""
    Cm = np.asarray(params.output, dtype=float)
    G1, G2 = scaled_gains(params, L1, L2, high_gain)
    A, B = low_rank_product(None, G1, Cm), low_rank_product(None, G2, Cm)
    return A.value, A.radius, B.value, B.radius


def observer_error_enclosure(params: ParameterSet, L1: NDArray[np.float64] | None = None,
                             L2: NDArray[np.float64] | None = None, *,
                             high_gain: bool = False) -> EnclosedMatrix:
    """The error matrix A~ in floating point with an entrywise bound of its formation error.

    Parameters
    ----------
    params : ParameterSet
        Nominal matrices, ``output`` C_m and ``epsilon``.
    L1, L2 : ndarray or None
        n x m gains; None takes them from ``params``.
    high_gain : bool
        Multiply L1 by ``lambda1 = 1/epsilon`` and L2 by ``lambda2 = 1/epsilon^2`` (the error
        dynamics of eq. observer); False gives the appendix's A~.
    """
    K0, H0 = nominal_model(params)
    n = params.n
    u = UNIT_ROUNDOFF / (1 - UNIT_ROUNDOFF)
    G1C, r1C, G2C, r2C = injection_enclosure(params, L1, L2, high_gain)
    B12 = np.eye(n) - G1C
    B22 = -H0.value - G2C
    rad12 = r1C + u * np.abs(B12)
    rad22 = r2C + H0.radius + u * np.abs(B22)
    value = np.block([[np.zeros((n, n)), B12], [-K0.value, B22]])
    radius = np.block([[np.zeros((n, n)), rad12], [K0.radius, rad22]])
    return EnclosedMatrix(value, inflate(inflate(radius)))


def observer_error_matrix(params: ParameterSet, L1: NDArray[np.float64] | None = None,
                          L2: NDArray[np.float64] | None = None, *,
                          high_gain: bool = False) -> NDArray[np.float64]:
    """A~ = [[0, I - L1 C_m], [-K0, -H0 - L2 C_m]] (appendix); with ``high_gain`` the gains are
    multiplied by ``lambda1 = 1/epsilon``, ``lambda2 = 1/epsilon^2`` as in eq. (observer).

    Raises
    ------
    ValueError
        When a gain is missing (None here and in ``params``) or has the wrong shape.
    """
    return observer_error_enclosure(params, L1, L2, high_gain=high_gain).value


def system_eigen(params: ParameterSet
                 ) -> tuple[NDArray[np.complex128], NDArray[np.complex128]] | None:
    """Eigenpairs of ``A0`` (:func:`observer_system_matrix`) from two n x n symmetric problems,
    when the nominal model is classically damped; None otherwise.

    With ``M0`` diagonal positive and ``K0^or``, ``H0^or`` symmetric, ``d = diag(M0)^-1/2``,
    ``K~ = d K0^or d``, ``H~ = d H0^or d``: when one orthonormal basis ``Phi`` diagonalises
    both (``K~ phi_i = k_i phi_i``, ``H~ phi_i = h_i phi_i``; checked on the eigenbasis of
    ``K~`` to ``MODAL_TOLERANCE n u ||H~||_2``), every mode of ``A0`` is a root of
    ``lambda^2 + h_i lambda + k_i = 0`` with eigenvector ``(d phi_i, lambda d phi_i)``: an
    O(n^3) symmetric eigendecomposition of n x n instead of a nonsymmetric one of 2n x 2n (8
    times the size, with a much larger constant).  The result has the form of
    ``np.linalg.eig(A0)`` (a conjugate pair adjacent, ``+`` first), for
    :func:`unobservable_modes`.  A numerical decomposition (the PBH report is an estimate, like
    the dense one).
    """
    M0 = np.asarray(params.nominal_mass, dtype=float)
    K = np.asarray(params.nominal_stiffness, dtype=float)
    H = np.asarray(params.nominal_viscosity, dtype=float)
    mass = np.diag(M0)
    if (np.count_nonzero(M0 - np.diag(mass)) or not np.all(mass > 0)
            or not (np.array_equal(K, K.T) and np.array_equal(H, H.T))):
        return None
    d = 1.0 / np.sqrt(mass)
    Kt, Ht = d[:, None] * K * d[None, :], d[:, None] * H * d[None, :]
    if not (np.all(np.isfinite(Kt)) and np.all(np.isfinite(Ht))):
        return None
    k, Phi = np.linalg.eigh(Kt)
    HPhi = Ht @ Phi
    h = np.einsum("ij,ij->j", Phi, HPhi)
    n = params.n
    if (np.linalg.norm(HPhi - Phi * h[None, :])
            > MODAL_TOLERANCE * n * UNIT_ROUNDOFF * np.linalg.norm(Ht, 2)):
        return None
    disc = h * h - 4.0 * k
    root = np.sqrt(np.abs(disc))
    # overdamped: the larger root first, the other from the product k (no cancellation)
    big = -0.5 * (h + root)
    with np.errstate(divide="ignore", invalid="ignore"):
        small = np.where(big != 0, k / big, 0.0)
    first = np.where(disc >= 0, big, -0.5 * h + 0.5j * root)
    second = np.where(disc >= 0, small, -0.5 * h - 0.5j * root)
    w = np.empty(2 * n, dtype=complex)
    w[0::2], w[1::2] = first, second
    shapes = d[:, None] * Phi
    shapes = np.repeat(shapes, 2, axis=1)
    V = np.vstack([shapes, shapes * w[None, :]]).astype(complex)
    return w, V


@dataclass(frozen=True)
class UnobservableModes:
    """Modes of ``(C, A0)`` the output cannot see (PBH eigenvector test).

    Attributes
    ----------
    count : int
        Number of unobservable eigenvalues (with multiplicity).
    eigenvalues : ndarray
        The unobservable eigenvalues; they are eigenvalues of ``A0 - L C`` for every ``L``.
    decay_bound : float
        ``-max Re`` of those eigenvalues: no gain gives a certified decay rate ``alpha`` at or
        above it (``inf`` when everything is observable).
    basis : ndarray
        Real basis (columns) of the unobservable subspace.
    observable_basis : ndarray
        Real modal basis of the observable modes (columns), with ``A0 V = V Lambda``.
    observable_block : ndarray
        ``Lambda``: real block-diagonal (1x1 real eigenvalues, 2x2 ``[[a, b], [-b, a]]`` pairs).
    largest_unobservable_measure, smallest_observable_measure : float
        ``||C v|| / (||C|| ||v||)`` on both sides of ``PBH_TOLERANCE`` (the gap of the decision).
    """

    count: int
    eigenvalues: NDArray[np.complex128]
    decay_bound: float
    basis: NDArray[np.float64] = field(repr=False)
    observable_basis: NDArray[np.float64] = field(repr=False)
    observable_block: NDArray[np.float64] = field(repr=False)
    largest_unobservable_measure: float
    smallest_observable_measure: float
    tolerance: float = PBH_TOLERANCE


def _real_modal_basis(w: NDArray[np.complex128],
                      V: NDArray[np.complex128]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Real basis and block-diagonal matrix of the modes with eigenvalues w (closed under
    conjugation), ``A V = V Lambda``."""
    cols: list[NDArray[np.float64]] = []
    blocks: list[NDArray[np.float64]] = []
    for lam, v in zip(w, V.T, strict=True):
        if lam.imag > 0:
            cols += [v.real, v.imag]
            blocks.append(np.array([[lam.real, lam.imag], [-lam.imag, lam.real]]))
        elif lam.imag == 0:
            cols.append(v.real)
            blocks.append(np.array([[lam.real]]))
    n = V.shape[0]
    if not cols:
        return np.zeros((n, 0)), np.zeros((0, 0))
    return np.column_stack(cols), scipy.linalg.block_diag(*blocks)


def unobservable_modes(A: NDArray[np.float64], C: NDArray[np.float64], *,
                       tol: float = PBH_TOLERANCE,
                       eigen: tuple[NDArray[np.complex128], NDArray[np.complex128]] | None = None
                       ) -> UnobservableModes:
    """Unobservable modes of ``(C, A)`` by the PBH eigenvector test.

    Eigenvalues closer than ``REPEATED_EIGENVALUE_TOLERANCE max(||A||_F, 1)`` (numerically
    repeated ones) are grouped; within a group the eigenspace (numerical rank r, r < k when the
    eigenvalue is defective) is rotated and its vectors with ``C v = 0`` (at least r - m) are
    unobservable.  A defective unobservable eigenvalue is counted by its eigenvectors only.
    For the paper's fault with ``C_m = (1/n) 1^T`` these are the modes antisymmetric under the
    left-right reflection of the fault (100 of 200).

    Parameters
    ----------
    A : ndarray
        N x N (e.g. :func:`observer_system_matrix`).
    C : ndarray
        m x N (e.g. :func:`output_matrix`).
    tol : float
        Relative PBH threshold.
    eigen : (ndarray, ndarray) or None
        Eigenpairs of ``A`` when the caller has them already (``np.linalg.eig(A)`` or
        :func:`system_eigen`; not recomputed).
    """
    w, V = np.linalg.eig(A) if eigen is None else eigen
    V = V / np.linalg.norm(V, axis=0)
    normC = np.linalg.norm(C, 2)
    if normC == 0:
        measure = np.zeros(len(w))
    else:
        measure = np.linalg.norm(C @ V, axis=0) / normC
    scale = max(np.linalg.norm(A), 1.0)
    order = np.lexsort((w.imag, w.real))
    groups: list[list[int]] = []
    for i in order:
        if groups and abs(w[i] - w[groups[-1][-1]]) <= REPEATED_EIGENVALUE_TOLERANCE * scale:
            groups[-1].append(int(i))
        else:
            groups.append([int(i)])
    unobs = np.zeros(len(w), dtype=bool)
    for grp in groups:
        if len(grp) == 1:
            unobs[grp[0]] = measure[grp[0]] <= tol
            continue
        # a repeated eigenvalue: orthonormal basis U of its eigenspace (numerical rank r < k
        # when defective), rotated by the right singular vectors of C U so that C sees the
        # first columns and not the last r - rank ones
        Vg = V[:, grp]
        k = len(grp)
        Ug, sg, _ = np.linalg.svd(Vg, full_matrices=False)
        r = int(np.sum(sg > EIGENSPACE_RANK_TOLERANCE * sg[0]))
        U = Ug[:, :r]
        _, sv, Zh = np.linalg.svd(C @ U)
        rank = int(np.sum(sv / max(normC, 1e-300) > tol))
        W = U @ Zh.conj().T
        V[:, grp] = np.hstack([W[:, :rank], Vg[:, :k - r], W[:, rank:]])
        measure[grp] = np.linalg.norm(C @ V[:, grp], axis=0) / max(normC, 1e-300)
        unobs[grp[k - (r - rank):]] = True
    Vu, _ = _real_modal_basis(w[unobs], V[:, unobs])
    Vo, Lam = _real_modal_basis(w[~unobs], V[:, ~unobs])
    eig_u = w[unobs]
    bound = math.inf if eig_u.size == 0 else float(-np.max(eig_u.real))
    return UnobservableModes(
        count=int(unobs.sum()), eigenvalues=eig_u, decay_bound=bound, basis=Vu,
        observable_basis=Vo, observable_block=Lam,
        largest_unobservable_measure=float(measure[unobs].max()) if unobs.any() else 0.0,
        smallest_observable_measure=float(measure[~unobs].min()) if (~unobs).any() else math.inf,
        tolerance=tol)


def estimate_mechanics(params: ParameterSet, L1: NDArray[np.float64] | None = None,
                       L2: NDArray[np.float64] | None = None, *, high_gain: bool = True
                       ) -> tuple[EnclosedMatrix, EnclosedMatrix]:
    """Stiffness and damping of the observer's own mechanics, enclosed.

    The estimate of eq. (observer) obeys ``x^2' = B x^3 + G1 y``, ``M0 x^3' = -K0^or x^2
    - D x^3 - F^_r + ...`` with ``B = I - G1 C_m``, ``D = H0^or + M0 G2 C_m`` (``G1 =
    lambda1 L1``, ``G2 = lambda2 L2``); returned: ``K0^or B`` and ``D`` with entrywise
    bounds of their formation errors.
    """
    return (estimate_stiffness(params, L1, L2, high_gain=high_gain),
            estimate_damping(params, L1, L2, high_gain=high_gain))


def estimate_stiffness(params: ParameterSet, L1: NDArray[np.float64] | None = None,
                       L2: NDArray[np.float64] | None = None, *, high_gain: bool = True
                       ) -> EnclosedMatrix:
    """``K0^or B = K0^or (I - G1 C_m)`` of :func:`estimate_mechanics` alone (the same numbers)."""
    return _mechanics_term(params, L1, L2, high_gain, damping=False)


def estimate_damping(params: ParameterSet, L1: NDArray[np.float64] | None = None,
                     L2: NDArray[np.float64] | None = None, *, high_gain: bool = True
                     ) -> EnclosedMatrix:
    """``D = H0^or + M0 G2 C_m`` of :func:`estimate_mechanics` alone (the same numbers)."""
    return _mechanics_term(params, L1, L2, high_gain, damping=True)


def _mechanics_term(params: ParameterSet, L1: NDArray[np.float64] | None,
                    L2: NDArray[np.float64] | None, high_gain: bool, *, damping: bool
                    ) -> EnclosedMatrix:
    """``K0^or - K0^or G1 C_m`` or ``H0^or + M0 G2 C_m``, enclosed (few n x n temporaries)."""
    G1, G2 = scaled_gains(params, L1, L2, high_gain)
    Cm = np.asarray(params.output, dtype=float)
    if damping:
        base = np.asarray(params.nominal_viscosity, dtype=float)
        prod = low_rank_product(np.asarray(params.nominal_mass, dtype=float), G2, Cm)
    else:
        base = np.asarray(params.nominal_stiffness, dtype=float)
        prod = low_rank_product(base, G1, Cm)
    product, radius = prod.value, prod.radius        # this function's own arrays
    del prod
    if not damping:
        np.negative(product, out=product)            # sign -1: exact
    value = base + product
    del product
    radius += _scaled_abs(value, UNIT_ROUNDOFF / (1 - UNIT_ROUNDOFF))
    return EnclosedMatrix(value, inflate_in_place(inflate_in_place(radius)))


@dataclass(frozen=True)
class DampingTest:
    """Rump's test of the symmetric part of the estimate's damping ``D`` (:func:`estimate_damping`),
    its rounding enclosed, with what the checks report of D.

    Attributes
    ----------
    finite : bool
        D and its radius are finite (else ``test`` fails its input check).
    test : PDVerification
        ``verify_positive_definite(D, radius=rD, symmetrize=True)``.
    norm : float
        ``||D||_F``.
    """

    finite: bool
    test: PDVerification
    norm: float


def damping_test(params: ParameterSet, L1: NDArray[np.float64] | None = None,
                 L2: NDArray[np.float64] | None = None, *, high_gain: bool = True,
                 refine: bool = True) -> DampingTest:
    """:class:`DampingTest` of ``D = H0^or + M0 G2 C_m`` (``refine``: passed to the test);
    with the set's own gains (L1, L2 None) answered once inside
    :func:`~passivity_cert.verify.memory.shared_verifications` (``observer_hurwitz``,
    ``observer_sliding_hurwitz`` and ``observer_friction_well_posed`` all ask it; the set is
    immutable)."""
    def run() -> DampingTest:
        damping = estimate_damping(params, L1, L2, high_gain=high_gain)
        D, rD = damping.value, damping.radius
        return DampingTest(bool(np.all(np.isfinite(D)) and np.all(np.isfinite(rD))),
                           verify_positive_definite(D, radius=rD, symmetrize=True,
                                                    refine=refine),
                           float(np.linalg.norm(D)))

    if L1 is not None or L2 is not None:
        return run()
    return shared_answer(("damping_test", params, high_gain, refine), run)


def certify_dissipation(params: ParameterSet, L1: NDArray[np.float64] | None = None,
                        L2: NDArray[np.float64] | None = None, *,
                        high_gain: bool = True, refine: bool = True) -> DecayCertificate:
    """Hurwitz by the error's mechanical energy, for ``L1 = 0`` (no decay rate).

    With ``L1 = 0`` the error obeys ``M0 e3' = -K0^or e2 - D e3``, ``e2' = e3``, with
    ``D = H0^or + M0 G2 C_m`` (``G2 = lambda2 L2``, or ``L2`` without the high gain).  For
    ``V = e3^T M0 e3 / 2 + e2^T K0^or e2 / 2`` with ``M0``, ``K0^or`` symmetric positive
    definite, ``dV/dt = -e3^T D e3``; if the symmetric part of ``D`` is positive definite,
    ``dV/dt = 0`` forces ``e3 = 0`` and then ``K0^or e2 = 0``, ``e2 = 0`` (LaSalle), so ``A~``
    is Hurwitz.  All three are proved with Rump's test, the rounding of forming ``D`` enclosed.
    This certifies ``A~`` when its slowest mode is too slow (relative to its fastest) for the
    Lyapunov LMI in floating point, as for a very small epsilon, where the averaged-velocity
    injection overdamps the mean mode (``docs/observer.md``).  ``refine``: report the
    largest proved ``lambda_min(sym D)`` as the dissipation margin (False: ``> 0`` only,
    margin 0, for a matrix whose verdict alone is reported).
    """
    if np.any(_gains(params, L1, L2)[0] != 0):
        return DecayCertificate(Status.FAIL, math.nan, math.nan,
                                "error energy: applies to L1 = 0 only")
    M0 = np.asarray(params.nominal_mass, dtype=float)
    K0 = np.asarray(params.nominal_stiffness, dtype=float)
    damping = damping_test(params, L1, L2, high_gain=high_gain, refine=refine)
    if not damping.finite:
        return DecayCertificate(Status.FAIL, math.nan, math.nan,
                                "error energy: D = H0^or + M0 lambda2 L2 C_m overflows")
    tests = (("M0", verify_positive_definite(M0, refine=False)),
             ("K0^or", verify_positive_definite(K0, refine=False)),
             ("sym(D)", damping.test))
    method = ("error energy V = e3^T M0 e3 / 2 + e2^T K0^or e2 / 2, dV/dt = -e3^T D e3 "
              "(LaSalle); Rump's test on M0, K0^or and the symmetric part of "
              "D = H0^or + M0 lambda2 L2 C_m, its rounding enclosed")
    for name, test in tests:
        if not test.passed:
            witness = {"matrix": name, "reason": test.reason, **(test.witness or {})}
            return DecayCertificate(Status.FAIL, math.nan, math.nan,
                                    f"{method}: {name} not proved positive definite",
                                    witness=witness)
    lower = tests[2][1].lower_bound
    scale = damping.norm
    return DecayCertificate(Status.PASS, 0.0, math.nan, method,
                            dissipation=Margin(lower, lower / scale, "Pa s/m"))


def failed_check(detail: str, method: str, values: dict[str, Any],
                 witness: dict[str, Any] | None = None,
                 margin: Margin = NO_MARGIN) -> Check:
    """The failed ``observer_hurwitz`` check with its detail, method, values and witness."""
    return Check(id=CHECK_ID, status=Status.FAIL, margin=margin, method=method, detail=detail,
                 witness=witness, values=values)


def check_observer_hurwitz(params: ParameterSet, L1: NDArray[np.float64] | None = None,
                           L2: NDArray[np.float64] | None = None, *,
                           high_gain: bool = True) -> Check:
    """observer_hurwitz: the observer error matrix is Hurwitz, with a certified decay rate.

    Certifies ``P > 0``, ``A~^T P + P A~ + 2 alpha P < 0`` (rigorously, rounding of forming A~
    and the LMI enclosed) for the error matrix of eq. (observer) with ``lambda1 = 1/epsilon``,
    ``lambda2 = 1/epsilon^2`` (``high_gain=True``, what the ISS argument needs) or for the
    appendix's A~ without the factors (``high_gain=False``).  The other matrix is certified
    too and reported under ``values["other"]``.

    Parameters
    ----------
    params : ParameterSet
    L1, L2 : ndarray or None
        Gains; None takes ``params.L1`` / ``params.L2``.
    high_gain : bool
        Which matrix decides the status.

    Returns
    -------
    Check
        Margin: the certified alpha (1/s), relative to ``||A~||_F``.  Values: certified alpha,
        spectral abscissa, unobservable count and decay bound, both matrices' results.
    """
    start = time.perf_counter()
    dim = 2 * params.n
    if not _nominal_finite(params):                                           # A0 overflows
        return failed_check(OVERFLOW_MESSAGE, "input check", {"state_dimension": dim})
    large = dim > DENSE_SPECTRUM_LIMIT
    values: dict[str, Any] = {"state_dimension": dim, "high_gain": high_gain,
                              "epsilon": params.epsilon}
    if large:
        values["unobservable_count"] = None   # a dense eigendecomposition: skipped, see below
        modes = None
    else:
        modes = unobservable_modes(observer_system_matrix(params), output_matrix(params),
                                   eigen=system_eigen(params))
        values.update({
            "unobservable_count": modes.count,
            "unobservable_decay_bound": modes.decay_bound,
            "unobservable_slowest": None if modes.count == 0 else {
                "re": float(modes.eigenvalues[np.argmax(modes.eigenvalues.real)].real),
                "im": float(abs(modes.eigenvalues[np.argmax(modes.eigenvalues.real)].imag))}})
    try:
        _gains(params, L1, L2)
    except ValueError as exc:
        return failed_check(f"{exc}; nothing to certify", "input check", values)
    results = {}
    for hg in (high_gain, not high_gain):
        # the other matrix reports its verdict only: no refined dissipation bound
        energy = certify_dissipation(params, L1, L2, high_gain=hg,
                                     refine=hg == high_gain) if large else None
        if energy is not None and energy.passed:
            results[hg] = (None, energy)     # no dense Schur form (nor A~) at this size
            continue
        if dim > DENSE_DECAY_LIMIT:
            return Check.not_available(
                CHECK_ID, params.n, f"the error energy did not certify A~ ({energy.method}) "
                f"and the Lyapunov route needs dense Schur forms of {dim} x {dim} (up to "
                f"{DENSE_DECAY_LIMIT} states, observer.DENSE_DECAY_LIMIT)", units="1/s")
        enc = observer_error_enclosure(params, L1, L2, high_gain=hg)
        cert = certify_decay(enc.value, enc.radius)
        if not cert.passed and math.isfinite(cert.spectral_abscissa):
            energy = energy or certify_dissipation(params, L1, L2, high_gain=hg,
                                                   refine=hg == high_gain)
            if energy.passed:
                cert = dataclasses.replace(energy, spectral_abscissa=cert.spectral_abscissa,
                                           tries=cert.tries)
        results[hg] = (enc, cert)
    enc, cert = results[high_gain]
    _, other = results[not high_gain]
    name = "eq. (observer) error matrix with lambda1 = 1/eps, lambda2 = 1/eps^2" if high_gain \
        else "appendix A~ (no lambda factors)"
    other_name = "appendix A~ (no lambda factors)" if high_gain else \
        "eq. (observer) error matrix with lambda factors"
    values.update({
        "alpha_certified": cert.alpha,
        "spectral_abscissa": cert.spectral_abscissa,
        "matrix": name,
        "other": {"matrix": other_name, "status": other.status, "alpha_certified": other.alpha,
                  "spectral_abscissa": other.spectral_abscissa},
        "time_s": time.perf_counter() - start,
    })
    if modes is None:
        unobs = (f"observability not analysed (dense eigendecomposition skipped above "
                 f"{DENSE_SPECTRUM_LIMIT} states)")
    elif modes.count:
        unobs = (f"{modes.count} of {dim} modes unobservable from y_m (any gain: "
                 f"alpha < {modes.decay_bound:.6g} 1/s)")
    else:
        unobs = "all modes observable"
    if not cert.passed:
        decay = -cert.spectral_abscissa        # estimate; <= 0 when an eigenvalue is unstable
        if not math.isfinite(decay):
            return failed_check(f"{name}: {cert.method}; {unobs}", cert.method, values)
        detail = (f"{name}: not certified Hurwitz, spectral abscissa "
                  f"{cert.spectral_abscissa:.6g} 1/s; {unobs}")
        norm = float(np.linalg.norm(enc.value))
        return failed_check(detail, cert.method, values, cert.witness,
                           Margin(decay, decay / norm if norm > 0 else -math.inf, "1/s"))
    # ||A~||_F (A~ is not formed when the error energy decided first, above the limit)
    norm = math.nan if enc is None else float(np.linalg.norm(enc.value))
    other_text = f"{other_name}: " + (f"alpha = {other.alpha:.6g}" if other.passed
                                      else "not certified Hurwitz")
    if cert.dissipation is not None:
        why = (f"spectral abscissa {cert.spectral_abscissa:.6g} 1/s, too close to 0 against "
               f"||A~|| = {norm:.3g} for the LMI" if math.isfinite(cert.spectral_abscissa)
               else f"the LMI not tried above {DENSE_SPECTRUM_LIMIT} states")
        detail = (f"{name}: certified Hurwitz by the error energy (dissipation "
                  f"lambda_min(sym D) > {cert.dissipation.absolute:.6g} Pa s/m), no decay rate "
                  f"certified ({why}); {unobs}; {other_text}")
        margin = cert.dissipation
    else:
        detail = (f"{name}: certified decay rate alpha = {cert.alpha:.6g} 1/s (spectral "
                  f"abscissa {cert.spectral_abscissa:.6g}); {unobs}; {other_text}")
        margin = Margin(cert.alpha, cert.alpha / norm if norm > 0 else math.inf, "1/s")
    return Check(id=CHECK_ID, status=Status.PASS, margin=margin, method=cert.method,
                 detail=detail, values=values)
