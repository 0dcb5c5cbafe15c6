"""The friction box LCP on operator products, without dense blocks (issue #23).

The problem of ``sim.lcp``: find lambda and w with ``w = W lambda + b``, ``lo <= lambda <= hi``
and complementarity, for the step matrix W of the theta step (symmetric positive definite for
the plant; with a positive definite symmetric part for an observer with output injection).
Here W and its inverse What are known only through products (``StepProducts``, one product a
few passes over n numbers per row of the modal basis; a principal block's product through the
basis's rows of the block, ``restricted_times``), so no n x n block is formed or factorised
and the memory stays that of the basis.

Method: the primal-dual active-set rule of ``sim.lcp`` (a semismooth Newton method, the same
set update from ``lambda - w / W_ii``), with each set's linear system solved by a
preconditioned Krylov method on the smaller of its two index sets, F (free) and A (at a bound):

* dual, F the smaller: ``W_FF lambda_F = -(b + W_FA lambda_A)_F``, preconditioned by What_FF,
  solved for the correction d of the current lambda_F: ``W_FF d = -(W lambda + b)_F``.  The
  product w = W lambda + b of the previous set is kept, and the entries the set rule moved
  onto their bounds enter through ``StepProducts.block_times`` (W[F, moved] times their
  move: (|F| + |moved|) n flops), so no product with the whole basis forms the right-hand
  side;
* primal, A the smaller: ``What_AA w_A = lambda_A + r_A`` with r = What b, preconditioned by
  W_AA; then ``lambda_F = (What w - r)_F`` (w_F = 0), and the set rule takes w from the solve.

A set whose smaller side has at most ``direct_size(n)`` = 12 sqrt(n) entries is solved
directly instead: its block (``StepProducts.block``, at most 144 n numbers: O(n) memory, never
n x n) is formed through the modal basis (2 k^2 n flops), factorised once per set and step
size and kept (``BlockFactors``, within a budget of n^2 / 4 numbers per operator, at least
16 blocks of the direct size), so the
joint Newton's LCPs on one set cost two products and two triangular solves.  A larger set
goes to the Krylov method, started on a revisit from the span of its earlier solutions
(``SetSolutions``): in the first two days of the 50 x 50 loop half of the 1328 set solves were
revisits, but 458 of 677 sets were seen only once and 145 twice, so a block factorised on a
set's second or third visit is seldom used again: with the rows and the restarts those two
days took 83 CPU s with blocks from the third visit (up to 40 sqrt(n)) and 67 s without (135 s
before the three changes, blocks from the second visit).

Each preconditioner is the other operator's block: by the Schur complement identity
``(W_FF)^{-1} = What_FF - What_FA (What_AA)^{-1} What_AF``, so the preconditioned matrix is the
identity plus the coupling between the two sets.  On the generated faults (n = 900, cond(W) =
25, any split of a disc of slipping elements) CG reaches a relative residual of 1e-12 in 10-13
iterations this way, where Jacobi takes 20-46.  CG serves a symmetric W (the plant's, and an
observer's whose injection is symmetric positive semidefinite, ``LowRank.symmetric_psd``),
GMRES any other.

Accuracy criterion: the result is ``solved`` when the scaled KKT residual of ``sim.lcp`` (the
largest violation of complementarity over max(|b|, |W lambda|), bound violations over the
box's width), evaluated on a fresh product ``w = W lambda + b`` after the last set, is at most
``tol`` (1e-9, the dense solver's threshold).  The Krylov solves run to ``KRYLOV_RTOL``
relative residual, far below it (the dual correction's relative to max(||b_F||,
||(W lambda)_F||), the size of the terms of the equations it corrects).  However the
iteration ends (the set unchanged, a set revisited in a degenerate LCP, the iteration budget
spent, a Krylov method that did not converge), that check decides: ``failed`` with the
residual above ``tol``, never a solution that was not checked.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lu_factor, lu_solve
from scipy.sparse.linalg import LinearOperator, cg, gmres, minres

from sim.lcp import KeptBlocks, LCPResult, _kkt_violation, _set_update

__all__ = ["FLOOR_BLOCKS", "KRYLOV_RTOL", "BlockFactors", "KrylovFailure",
           "KrylovSolution", "SetSolutions", "StepProducts", "block_floor_bytes", "direct_size",
           "krylov_solve", "solve_operator_lcp"]

KRYLOV_RTOL = 1e-13
"""Relative residual of every Krylov solve of the operator LCP and the step's Newton method.
The joint plant-controller Newton (``sim.timestepping.joint``, finite-difference Jacobians of
relative step 1e-7) needs the LCPs this tight: on the first 5 days of the 50 x 50 loop 1e-12
took 356 joint evaluations and 3 rejected steps (274 CPU s), 1e-13 171 and none (151 s),
1e-14 170 (175 s), 1e-15 180 (188 s)."""

TRUE_RESIDUAL_FACTOR = 1e3
"""A Krylov solve fails when its true relative residual ||rhs - A x|| / ||rhs||, recomputed
after the method stops, exceeds this many times its tolerance (the methods' own residual
recurrences drift from the true one by rounding)."""

KRYLOV_MAXITER = 500
"""Krylov iterations before a solve counts as failed (measured: 10-13 on the faults)."""


class StepProducts(Protocol):
    """The step matrix W and its inverse What as products (``sim.timestepping.products``)."""

    n: int
    symmetric: bool  # W symmetric positive definite (CG), else GMRES
    diag: NDArray[np.float64]  # diag(W)

    def __matmul__(self, x: NDArray) -> NDArray:  # W x
        ...

    def inverse_times(self, x: NDArray) -> NDArray:  # What x
        ...

    def block(self, idx: NDArray, inverse: bool) -> NDArray:  # W[idx, idx] or What[idx, idx]
        ...

    def restricted_times(self, idx: NDArray, inverse: bool) -> Callable[[NDArray], NDArray]:
        ...  # x_I -> What_II x_I (inverse) or W_II x_I

    def block_times(self, rows: NDArray, cols: NDArray, x: NDArray) -> NDArray:
        ...  # W[rows, cols] x

    factors: BlockFactors  # the kept factorisations of its blocks (shared by step sizes)
    solutions: SetSolutions  # earlier Krylov solutions per set (shared by step sizes)
    key: object  # which step size the products are of (hashable)


DIRECT_FACTOR = 12
"""``direct_size(n) = DIRECT_FACTOR sqrt(n)``: on the 20 x 20 fault's 360-day loop 16.3 CPU s
against 33.6 s with 4 sqrt(n) (20 sqrt(n): 15.8 s); on the first two days of the 50 x 50
loop (Krylov solves to 1e-12 then) 67 CPU s against 63 s with 6 sqrt(n), 158 s with 20 sqrt(n)."""


def direct_size(n: int) -> int:
    """Largest smaller side of a set that the LCP solves by a factorised block
    (``DIRECT_FACTOR`` sqrt(n)).

    Parameters
    ----------
    n : int
        The LCP's size.

    Returns
    -------
    int
    """
    return int(DIRECT_FACTOR * math.isqrt(n))


FLOOR_BLOCKS = 16
"""Blocks of the largest direct size that ``BlockFactors`` keeps at least, whatever n
(``block_floor_bytes``): at n = 400 the 2 n^2 bytes alone hold one block of 200 elements,
and two sets used in turn (a step's predictor and frozen-threshold LCPs) then factorised
their blocks again at every use (the 20 x 20 year: 5954 factorisations against 2078)."""


def block_floor_bytes(n: int) -> int:
    """Bytes of ``FLOOR_BLOCKS`` blocks of the largest directly solved side, min(12 sqrt(n),
    n / 2): O(n), 5.1 MB at n = 400, 46 MB at n = 2500, below 2 n^2 from n = 9216.

    Parameters
    ----------
    n : int
        The operator's size.

    Returns
    -------
    int
    """
    return 8 * FLOOR_BLOCKS * min(direct_size(n), n // 2) ** 2


class BlockFactors(KeptBlocks):
    """LU factors of blocks of an operator's W and What, kept per (step size, set) (LRU).

    At most ``max_entries`` blocks and ``max_bytes`` (default 2 n^2 bytes, a quarter of one
    n x n array, 200 MB at n = 10,000, shared by every step size of the operator; at least
    ``block_floor_bytes(n)``).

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
        super().__init__(max_entries, max(2.0 * n * n, block_floor_bytes(n))
                         if max_bytes is None else max_bytes)

    def solve(self, products: StepProducts, idx: NDArray, inverse: bool,
              rhs: NDArray) -> NDArray:
        """``block(idx, inverse)^{-1} rhs``, the block factorised once per step and set."""
        key = (products.key, inverse, idx.tobytes())
        hit = self._take(key)
        fresh = hit is None
        if fresh:
            hit = lu_factor(products.block(idx, inverse), check_finite=False)
        self._keep(key, hit, fresh)
        return lu_solve(hit, rhs, check_finite=False)


class KrylovFailure(RuntimeError):
    """A Krylov solve did not reach its tolerance."""


class KrylovSolution(NamedTuple):
    """A Krylov solve that reached its tolerance: x, the iterations taken and ``product`` = A x
    (the product of the true-residual check, kept by ``SetSolutions``)."""

    x: NDArray[np.float64]
    iterations: int
    product: NDArray[np.float64]


def krylov_solve(apply: Callable[[NDArray], NDArray], rhs: NDArray, *,
                 preconditioner: Callable[[NDArray], NDArray] | None = None,
                 x0: NDArray | None = None, kind: str = "cg",
                 rtol: float = KRYLOV_RTOL, scale: float | None = None) -> KrylovSolution:
    """Solve ``A x = rhs`` for the operator ``apply`` by CG, MINRES or GMRES.

    From a start x0 the method solves for the correction ``A d = rhs - A x0`` to the same
    absolute residual, and returns x0 itself (no iteration) when it already meets ``rtol``
    (zero when rhs does, relative to a ``scale`` above ||rhs||).

    Parameters
    ----------
    apply : x -> A x on vectors of rhs's size
    rhs : (k,)
    preconditioner : x -> an approximation of A^{-1} x (symmetric positive definite for CG
        and MINRES), or None
    x0 : start, or None (zero)
    kind : ``"cg"`` (A symmetric positive definite), ``"minres"`` (symmetric, possibly
        indefinite) or ``"gmres"`` (any)
    rtol : relative residual ||rhs - A x|| / scale
    scale : the norm the residual is relative to, or None (||rhs||): a correction's
        right-hand side is measured against the size of the equations it corrects

    Returns
    -------
    KrylovSolution

    Raises
    ------
    KrylovFailure
        When the method stops above ``rtol`` (the iteration count and the method named).
    """
    if kind not in ("cg", "minres", "gmres"):
        raise ValueError(f"kind: expected 'cg', 'minres' or 'gmres', got {kind!r}")
    k = rhs.size
    if k == 0 or not np.any(rhs):
        return KrylovSolution(np.zeros(k), 0, np.zeros(k))
    norm = np.linalg.norm(rhs) if scale is None else scale
    x = np.zeros(k)
    residual, product = rhs, np.zeros(k)
    if x0 is not None and np.any(x0):
        x = np.asarray(x0, dtype=float)
        product = apply(x)
        residual = rhs - product
    if np.linalg.norm(residual) <= rtol * norm:
        return KrylovSolution(x, 0, product)
    relative = rtol * norm / np.linalg.norm(residual)
    a = LinearOperator((k, k), matvec=apply, dtype=float)
    m = None if preconditioner is None else LinearOperator((k, k), matvec=preconditioner,
                                                          dtype=float)
    count = [0]

    def counted(_: object) -> None:
        count[0] += 1

    if kind == "cg":
        d, info = cg(a, residual, rtol=relative, atol=0.0, maxiter=KRYLOV_MAXITER, M=m,
                     callback=counted)
    elif kind == "minres":
        d, info = minres(a, residual, rtol=relative, maxiter=KRYLOV_MAXITER, M=m,
                         callback=counted)
    else:
        d, info = gmres(a, residual, rtol=relative, atol=0.0, restart=60,
                        maxiter=KRYLOV_MAXITER, M=m, callback=counted,
                        callback_type="pr_norm")
    x = x + d
    # the true residual, one more product: scipy's MINRES reports success (info 0) on its
    # least-squares and ill-conditioning stops, and measures ||r|| / (||A|| ||x||)
    product = apply(x) if np.all(np.isfinite(x)) else None
    achieved = np.inf if product is None else np.linalg.norm(rhs - product) / norm
    if info != 0 or not achieved <= TRUE_RESIDUAL_FACTOR * rtol:
        raise KrylovFailure(f"{kind} stopped after {count[0]} iterations at a relative "
                            f"residual {achieved:.3g} above {rtol:g} (info {info})")
    return KrylovSolution(x, count[0], product)


SPACE_COLUMNS = 8
"""Earlier solutions kept per set (``SetSolutions``): within one step size the LCP data of a
set vary in the q pressure directions and the observer's output, q + 2 = 6 on the paper's
fault."""


class SetSolutions:
    """Earlier Krylov solutions on each set, to start the next solve on that set from their span.

    Within a step the joint plant-controller Newton solves the same friction LCP under
    different pressures, and on one set the right-hand sides then differ only in the q
    pressure directions (the thresholds are affine in p).  For each (step size, operator side,
    set) the last ``SPACE_COLUMNS`` pairs (x_i, A x_i) are kept, and a new right-hand side r
    starts from ``x0 = X c`` with c minimising ``||r - (A X) c||`` (the projection of Fischer,
    "Projection techniques for iterative solution of Ax = b with successive right-hand sides",
    Comput. Methods Appl. Mech. Engrg. 163, 1998, in its minimal-residual form for a
    non-symmetric A): one product checks it (``krylov_solve``), and a right-hand side in the
    span needs no iteration.  At most ``max_entries`` sets (least recently used dropped).
    """

    def __init__(self, max_entries: int = 128) -> None:
        self._spaces: dict[tuple[object, bool, bytes], deque] = {}
        self.max_entries = max_entries

    def start(self, key: tuple[object, bool, bytes], rhs: NDArray) -> NDArray | None:
        """The projection start for ``rhs`` on the set ``key``, None without earlier solves."""
        pairs = self._spaces.get(key)
        if not pairs:
            return None
        X = np.column_stack([x for x, _ in pairs])
        AX = np.column_stack([ax for _, ax in pairs])
        c = np.linalg.lstsq(AX, rhs, rcond=1e-10)[0]
        return X @ c

    def add(self, key: tuple[object, bool, bytes], solution: KrylovSolution) -> None:
        """Keep a solution (x, A x) of the set ``key``."""
        pairs = self._spaces.pop(key, None)
        if pairs is None:
            pairs = deque(maxlen=SPACE_COLUMNS)
            while len(self._spaces) >= self.max_entries:
                self._spaces.pop(next(iter(self._spaces)))
        pairs.append((solution.x, solution.product))
        self._spaces[key] = pairs


def _block_solve(W: StepProducts, idx: NDArray, inverse: bool, rhs: NDArray,
                 scale: float | None = None) -> tuple[NDArray, int]:
    """``What_II^{-1} rhs`` (``inverse``) or ``W_II^{-1} rhs``, I = idx: a factorised block
    (``BlockFactors.solve``) up to ``direct_size(n)``, else the Krylov method preconditioned
    by the other operator's block and started from the set's earlier solutions
    (``SetSolutions``), to ``KRYLOV_RTOL`` relative to ``scale`` (default ||rhs||).
    Returns (x, Krylov iterations)."""
    if idx.size <= direct_size(W.n):
        return W.factors.solve(W, idx, inverse, rhs), 0
    key = (W.key, inverse, idx.tobytes())
    solution = krylov_solve(W.restricted_times(idx, inverse), rhs,
                            preconditioner=W.restricted_times(idx, not inverse),
                            x0=W.solutions.start(key, rhs), scale=scale,
                            kind="cg" if W.symmetric else "gmres")
    W.solutions.add(key, solution)
    return solution.x, solution.iterations


class _Current(NamedTuple):
    """w = W lam + b of the current lam, kept as the product ``w`` of an earlier lam and the
    entries moved since (``moved``, by ``delta``: the set rule put them on their bounds)."""

    w: NDArray
    moved: NDArray
    delta: NDArray

    def rows(self, W: StepProducts, idx: NDArray) -> NDArray:
        """(W lam + b)[idx]: ``W[idx, moved] delta`` through ``block_times``, nothing whole."""
        if not self.moved.size:
            return self.w[idx]
        return self.w[idx] + W.block_times(idx, self.moved, self.delta)


def _moved(w: NDArray, diag: NDArray, lo: NDArray, hi: NDArray, lam: NDArray,
           state: NDArray) -> tuple[_Current, bool]:
    """The set rule (``sim.lcp._set_update``) from w = W lam + b: the new set's ``_Current``
    and whether the set changed."""
    before = lam.copy()
    changed = _set_update(diag, w, lo, hi, lam, state)
    moved = np.flatnonzero(lam != before)
    return _Current(w, moved, lam[moved] - before[moved]), changed


def _solve_set(W: StepProducts, b: NDArray, r: NDArray | None, lam: NDArray,
               state: NDArray, current: _Current | None
               ) -> tuple[int, NDArray | None, NDArray | None]:
    """Put lam on the set ``state`` (bound entries fixed).

    ``current``: W lam + b before the solve, or None.  Returns (Krylov iterations, r = What b,
    W lam + b after the solve when the solve gives it: the primal side's w).
    """
    n = W.n
    free = state == 0
    nf = int(np.count_nonzero(free))
    if nf == 0:
        return 0, r, None
    if n - nf < nf:
        # primal: What_AA w_A = lam_A + r_A, lam_F = (What w - r)_F, w_F = 0
        if r is None:
            r = W.inverse_times(b)
        idx = np.flatnonzero(~free)
        w = np.zeros(n)
        its = 0
        if idx.size:
            w[idx], its = _block_solve(W, idx, True, lam[idx] + r[idx])
        lam[free] = (W.inverse_times(w) - r)[free]
        return its, r, w
    # dual: W_FF lam_F = -(b + W_FA lam_A)_F, solved for the correction of the current
    # lam_F, whose residual is -(W lam + b)_F
    idx = np.flatnonzero(free)
    if current is None:
        current = _Current(W @ lam + b, idx[:0], lam[:0])
    residual = -current.rows(W, idx)
    scale = max(np.linalg.norm(b[idx]), np.linalg.norm(residual + b[idx]))
    correction, its = _block_solve(W, idx, False, residual, scale)
    lam[idx] += correction
    return its, r, None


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
        current = None
    else:
        current = _moved(W @ lam + b, W.diag, lo, hi, lam, state)[0]
    r = inverse_b
    seen: set[bytes] = set()
    iterations = 0
    fresh = None  # W lam + b of the current lam by a product with W (the check), or None
    try:
        for _ in range(max_iter):
            key = state.tobytes()
            if key in seen:
                break  # the set rule cycles (a degenerate LCP): the check below decides
            seen.add(key)
            its, r, w = _solve_set(W, b, r, lam, state, current)
            iterations += its
            if w is None:
                w = fresh = W @ lam + b
            current, changed = _moved(w, W.diag, lo, hi, lam, state)
            if not changed:
                break
            fresh = None  # lam moved onto the new set's bounds
    except KrylovFailure:
        pass  # lam is that of the last set solved: the check below decides
    w = W @ lam + b if fresh is None else fresh
    residual = float(_kkt_violation(w - b, b, lo, hi, lam, w))
    return LCPResult(lam=lam, w=w, status="solved" if residual <= tol else "failed", sweeps=0,
                     iterations=iterations, method="operator_pdas", residual=residual,
                     active=state.astype(np.int8))
