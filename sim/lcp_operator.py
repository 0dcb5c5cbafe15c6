"""The friction box LCP on operator products, without dense blocks (issue #23).

The problem of ``sim.lcp``: find lambda and w with ``w = W lambda + b``, ``lo <= lambda <= hi``
and complementarity, for the step matrix W of the theta step (symmetric positive definite for
the plant; with a positive definite symmetric part for an observer with output injection).
Here W and its inverse What are known only through products (``StepProducts``, one product a
few passes over n numbers per row of the modal basis), so no n x n block is formed or
factorised and the memory stays that of the basis.

Method: the primal-dual active-set rule of ``sim.lcp`` (a semismooth Newton method, the same
set update from ``lambda - w / W_ii``), with each set's linear system solved by a
preconditioned Krylov method on the smaller of its two index sets, F (free) and A (at a bound):

* dual, F the smaller: ``W_FF lambda_F = -(b + W_FA lambda_A)_F``, preconditioned by What_FF;
* primal, A the smaller: ``What_AA w_A = lambda_A + r_A`` with r = What b, preconditioned by
  W_AA; then ``lambda_F = (What w - r)_F`` (w_F = 0).

A set whose smaller side has at most ``direct_size(n)`` = 12 sqrt(n) entries, or up to
``DIRECT_REUSED`` = 40 sqrt(n) on its second visit in the same step size, is solved directly
instead: its block (``StepProducts.block``, at most 1600 n numbers: O(n) memory, never n x n)
is formed through the modal basis (2 k^2 n flops), factorised once per set and step size and
kept (``BlockFactors``, within a budget of n^2 numbers per operator), so the joint Newton's
LCPs on one set cost two products and two triangular solves.  A large set seen once goes to
the Krylov method: in the first day of the 50 x 50 loop 802 blocks formed for 1217 set solves
cost more (0.12 s each) than the iterations they replaced.

Each preconditioner is the other operator's block: by the Schur complement identity
``(W_FF)^{-1} = What_FF - What_FA (What_AA)^{-1} What_AF``, so the preconditioned matrix is the
identity plus the coupling between the two sets.  On the generated faults (n = 900, cond(W) =
25, any split of a disc of slipping elements) CG reaches a relative residual of 1e-12 in 10-13
iterations this way, where Jacobi takes 20-46.  CG serves a symmetric W, GMRES the observer's.

Accuracy criterion: the result is ``solved`` when the scaled KKT residual of ``sim.lcp`` (the
largest violation of complementarity over max(|b|, |W lambda|), bound violations over the
box's width), evaluated on a fresh product ``w = W lambda + b`` after the last set, is at most
``tol`` (1e-9, the dense solver's threshold).  The Krylov solves run to ``KRYLOV_RTOL``
relative residual, far below it.  However the iteration ends (the set unchanged, a set
revisited in a degenerate LCP, the iteration budget spent, a Krylov method that did not
converge), that check decides: ``failed`` with the residual above ``tol``, never a solution
that was not checked.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lu_factor, lu_solve
from scipy.sparse.linalg import LinearOperator, cg, gmres, minres

from sim.lcp import KeptBlocks, LCPResult, _kkt_violation, _set_update

__all__ = ["KRYLOV_RTOL", "BlockFactors", "KrylovFailure", "StepProducts", "direct_size",
           "krylov_solve", "restricted", "solve_operator_lcp"]

KRYLOV_RTOL = 1e-12
"""Relative residual of every Krylov solve of the operator LCP and the step's Newton method."""

TRUE_RESIDUAL_FACTOR = 1e3
"""A Krylov solve fails when its true relative residual ||rhs - A x|| / ||rhs||, recomputed
after the method stops, exceeds this many times its tolerance (the methods' own residual
recurrences drift from the true one by rounding)."""

KRYLOV_MAXITER = 500
"""Krylov iterations before a solve counts as failed (measured: 10-13 on the faults)."""


class StepProducts(Protocol):
    """The step matrix W and its inverse What as products (``sim.timestepping.products``)."""

    n: int
    symmetric: bool
    diag: NDArray[np.float64]  # diag(W)

    def __matmul__(self, x: NDArray) -> NDArray:  # W x
        ...

    def inverse_times(self, x: NDArray) -> NDArray:  # What x
        ...

    def block(self, idx: NDArray, inverse: bool) -> NDArray:  # W[idx, idx] or What[idx, idx]
        ...

    factors: BlockFactors  # the kept factorisations of its blocks (shared by step sizes)
    key: object  # which step size the products are of (hashable)


DIRECT_FACTOR = 12
"""``direct_size(n) = DIRECT_FACTOR sqrt(n)``: on the 20 x 20 fault's 360-day loop 16.3 CPU s
against 33.6 s with 4 sqrt(n) (20 sqrt(n): 15.8 s)."""

DIRECT_REUSED = 40
"""Sets up to ``DIRECT_REUSED`` sqrt(n) are factorised on their second visit."""


def direct_size(n: int, reused: bool = False) -> int:
    """Largest smaller side of a set that the LCP solves by a factorised block.

    Parameters
    ----------
    n : int
        The LCP's size.
    reused : bool
        False: on a set's first visit (``DIRECT_FACTOR`` sqrt(n)); True: once the set has
        been seen in the same step size (``DIRECT_REUSED`` sqrt(n)).

    Returns
    -------
    int
    """
    return int((DIRECT_REUSED if reused else DIRECT_FACTOR) * math.isqrt(n))


class BlockFactors(KeptBlocks):
    """LU factors of blocks of an operator's W and What, kept per (step size, set) (LRU).

    At most ``max_entries`` blocks and ``max_bytes`` (default 2 n^2 bytes: a quarter of one
    n x n array, 200 MB at n = 10,000, shared by every step size of the operator).

    Parameters
    ----------
    n : int
        The operator's size.
    max_entries : int
        Blocks kept.
    max_bytes : float or None
        Bytes of LU factors kept.
    """

    def __init__(self, n: int, max_entries: int = 64, max_bytes: float | None = None) -> None:
        super().__init__(max_entries, 2.0 * n * n if max_bytes is None else max_bytes)
        self._seen: dict[tuple[object, bool, bytes], None] = {}

    def solve(self, products: StepProducts, idx: NDArray, inverse: bool,
              rhs: NDArray) -> NDArray | None:
        """``block(idx, inverse)^{-1} rhs``, the block factorised once per step and set; None
        for a set above ``direct_size(n)`` on its first visit (the caller iterates)."""
        key = (products.key, inverse, idx.tobytes())
        hit = self._take(key)
        if hit is None and idx.size > direct_size(products.n):
            if key not in self._seen:
                self._seen[key] = None
                if len(self._seen) > 4 * self.max_entries:
                    self._seen.pop(next(iter(self._seen)))
                return None
        fresh = hit is None
        if fresh:
            hit = lu_factor(products.block(idx, inverse), check_finite=False)
        self._keep(key, hit, fresh)
        return lu_solve(hit, rhs, check_finite=False)


class KrylovFailure(RuntimeError):
    """A Krylov solve did not reach its tolerance."""


def restricted(times: Callable[[NDArray], NDArray], idx: NDArray, n: int
               ) -> Callable[[NDArray], NDArray]:
    """x_S -> (P embed(x_S))_S: the principal block of an operator on the index set ``idx``."""

    def apply(x: NDArray) -> NDArray:
        full = np.zeros(n)
        full[idx] = x
        return times(full)[idx]

    return apply


def krylov_solve(apply: Callable[[NDArray], NDArray], rhs: NDArray, *,
                 preconditioner: Callable[[NDArray], NDArray] | None = None,
                 x0: NDArray | None = None, kind: str = "cg",
                 rtol: float = KRYLOV_RTOL) -> tuple[NDArray, int]:
    """Solve ``A x = rhs`` for the operator ``apply`` by CG, MINRES or GMRES.

    Parameters
    ----------
    apply : x -> A x on vectors of rhs's size
    rhs : (k,)
    preconditioner : x -> an approximation of A^{-1} x (symmetric positive definite for CG
        and MINRES), or None
    x0 : start, or None (zero)
    kind : ``"cg"`` (A symmetric positive definite), ``"minres"`` (symmetric, possibly
        indefinite) or ``"gmres"`` (any)
    rtol : relative residual ||rhs - A x|| / ||rhs||

    Returns
    -------
    (x, iterations)

    Raises
    ------
    KrylovFailure
        When the method stops above ``rtol`` (the iteration count and the method named).
    """
    k = rhs.size
    if k == 0 or not np.any(rhs):
        return np.zeros(k), 0
    a = LinearOperator((k, k), matvec=apply, dtype=float)
    m = None if preconditioner is None else LinearOperator((k, k), matvec=preconditioner,
                                                          dtype=float)
    count = [0]

    def counted(_: object) -> None:
        count[0] += 1

    if kind == "cg":
        x, info = cg(a, rhs, x0=x0, rtol=rtol, atol=0.0, maxiter=KRYLOV_MAXITER, M=m,
                     callback=counted)
    elif kind == "minres":
        x, info = minres(a, rhs, x0=x0, rtol=rtol, maxiter=KRYLOV_MAXITER, M=m,
                         callback=counted)
    elif kind == "gmres":
        x, info = gmres(a, rhs, x0=x0, rtol=rtol, atol=0.0, restart=60,
                        maxiter=KRYLOV_MAXITER, M=m, callback=counted,
                        callback_type="pr_norm")
    else:
        raise ValueError(f"kind: expected 'cg', 'minres' or 'gmres', got {kind!r}")
    # the true residual, one more product: scipy's MINRES reports success (info 0) on its
    # least-squares and ill-conditioning stops, and measures ||r|| / (||A|| ||x||)
    achieved = (np.linalg.norm(rhs - apply(x)) / np.linalg.norm(rhs)
                if np.all(np.isfinite(x)) else np.inf)
    if info != 0 or not achieved <= TRUE_RESIDUAL_FACTOR * rtol:
        raise KrylovFailure(f"{kind} stopped after {count[0]} iterations at a relative "
                            f"residual {achieved:.3g} above {rtol:g} (info {info})")
    return x, count[0]


def _block_solve(W: StepProducts, idx: NDArray, inverse: bool, rhs: NDArray,
                 x0: NDArray | None) -> tuple[NDArray, int]:
    """``What_II^{-1} rhs`` (``inverse``) or ``W_II^{-1} rhs``, I = idx: a factorised block
    (``BlockFactors.solve``), else the Krylov method preconditioned by the other operator's
    block.  Returns (x, Krylov iterations)."""
    if idx.size <= direct_size(W.n, reused=True):
        x = W.factors.solve(W, idx, inverse, rhs)
        if x is not None:
            return x, 0
    n = W.n
    times, other = ((W.inverse_times, W.__matmul__) if inverse
                    else (W.__matmul__, W.inverse_times))
    return krylov_solve(restricted(times, idx, n), rhs, preconditioner=restricted(other, idx, n),
                        x0=x0, kind="cg" if W.symmetric else "gmres")


def _solve_set(W: StepProducts, b: NDArray, r: NDArray | None, lam: NDArray,
               state: NDArray) -> tuple[int, NDArray | None]:
    """Put lam on the set ``state`` (bound entries fixed): (Krylov iterations, r)."""
    n = W.n
    free = state == 0
    nf = int(np.count_nonzero(free))
    if nf == 0:
        return 0, r
    if n - nf < nf:
        # primal: What_AA w_A = lam_A + r_A, lam_F = (What w - r)_F
        if r is None:
            r = W.inverse_times(b)
        idx = np.flatnonzero(~free)
        w = np.zeros(n)
        its = 0
        if idx.size:
            w[idx], its = _block_solve(W, idx, True, lam[idx] + r[idx], None)
        lam[free] = (W.inverse_times(w) - r)[free]
        return its, r
    idx = np.flatnonzero(free)
    fixed = np.where(free, 0.0, lam)
    rhs = -(b + (W @ fixed))[idx]
    lam[idx], its = _block_solve(W, idx, False, rhs, lam[idx])
    return its, r


def solve_operator_lcp(W: StepProducts, b: NDArray, lo: NDArray, hi: NDArray,
                       x0: NDArray | None = None, *, active0: NDArray | None = None,
                       inverse_b: NDArray | None = None, tol: float = 1e-9,
                       max_iter: int = 50) -> LCPResult:
    """Solve the box LCP ``w = W lam + b``, ``lo <= lam <= hi`` on operator products.

    Parameters
    ----------
    W : StepProducts
        The LCP matrix and its inverse as products.
    b, lo, hi : (n,) float, finite ``lo <= hi``
    x0 : (n,) warm start for lam (projected onto the box), or None
    active0 : (n,) the active set (-1 / 0 / +1) of a previous solution, or None
    inverse_b : (n,) What b when the caller knows it (the step's right-hand side)
    tol : the scaled KKT residual below which the result is ``solved`` (module docstring)
    max_iter : set updates before the result counts as failed

    Returns
    -------
    LCPResult
        ``sweeps`` 0, ``iterations`` the Krylov iterations of every set, ``method``
        ``"operator_pdas"``.
    """
    n = b.size
    lam = np.zeros(n) if x0 is None else np.minimum(np.maximum(x0, lo), hi)
    state = np.zeros(n, dtype=np.int64)
    if active0 is not None:
        state[:] = active0
        lam = np.where(state == -1, lo, np.where(state == 1, hi, lam))
    else:
        _set_update(W.diag, W @ lam + b, lo, hi, lam, state)
    r = inverse_b
    seen: set[bytes] = set()
    iterations = 0
    w = None
    try:
        for _ in range(max_iter):
            key = state.tobytes()
            if key in seen:
                break  # the set rule cycles (a degenerate LCP): the check below decides
            seen.add(key)
            its, r = _solve_set(W, b, r, lam, state)
            iterations += its
            w = W @ lam + b
            if not _set_update(W.diag, w, lo, hi, lam, state):
                break
            w = None  # lam moved onto the new set's bounds
    except KrylovFailure:
        w = None
    if w is None:
        w = W @ lam + b
    residual = float(_kkt_violation(w - b, b, lo, hi, lam, w))
    return LCPResult(lam=lam, w=w, status="solved" if residual <= tol else "failed", sweeps=0,
                     iterations=iterations, method="operator_pdas", residual=residual,
                     active=state.astype(np.int8))
