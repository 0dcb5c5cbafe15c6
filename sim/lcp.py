"""Box-constrained LCP (mixed complementarity) for the forces of stuck friction elements.

Find lambda and w with::

    w = W lambda + b,   lo <= lambda <= hi,
    lambda_i = lo_i  =>  w_i >= 0,   lambda_i = hi_i  =>  w_i <= 0,
    lo_i < lambda_i < hi_i  =>  w_i = 0,

for a symmetric positive definite W (a non-symmetric W with positive definite symmetric part,
as in an observer with output injection, is accepted: PGS + primal-dual active set only).
These are the KKT conditions of the strictly convex QP
``min 1/2 lambda^T W lambda + b^T lambda`` over the box, so the solution is unique.  In the
time-stepping scheme lambda is the friction impulse of each element (box +-h F_s) and w its
end-of-step velocity; in the event-driven integrator lambda is the force of the stuck elements
and w their acceleration.

Method: a projected Gauss-Seidel sweep (numba) from the warm start identifies the active set
(or the caller passes the active set of a previous solution, ``active0``), then an exact
finisher solves the linear system on the identified free set and repeats with the primal-dual
active-set rule (a semismooth Newton method) until the set no longer changes; the answer is
then exact to rounding, not to an iteration tolerance.  Should the primal-dual rule cycle, a
primal active-set method (finite, monotone in the objective) finishes instead.

The linear systems of the finisher are solved with factorisations that a ``FactorCache`` keeps
per index set: in a time-stepping run the same W (one per step size) and the same stuck set
recur from one LCP to the next (Newton iterates of the joint step, the two passes of a step,
consecutive steps), so a set's factorisation is computed once and every further LCP on it
costs two matrix-vector products.  With the inverse of W known (``FactorCache(W, inverse=)``,
the ``What`` of the theta step) the free-set system is solved on the smaller of the two sets:
``W_FF lam_F = -(b + W_FA lam_A)_F`` (dual, F the free set) or, with ``r = W^{-1} b``,
``What_AA w_A = lam_A + r_A``, ``lam_F = (What w - r)_F`` (primal, A the set at a bound), so
a step where every element sticks (F = all, A empty) or every element slips costs no
factorisation at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

__all__ = ["FactorCache", "KeptBlocks", "LCPResult", "factor_cache_bytes", "solve_box_lcp",
           "solve_warm", "warm_up"]

_AT_LO, _FREE, _AT_HI = -1, 0, 1


@dataclass(frozen=True)
class LCPResult:
    """Solution of a box LCP.

    Attributes
    ----------
    lam, w : (n,) the multipliers and w = W lam + b
    status : "solved" (KKT verified to rounding) or "failed"
    sweeps : projected Gauss-Seidel sweeps used
    iterations : finisher iterations (linear solves on an identified set)
    method : "pdas" or "primal_active_set" (which finisher closed the problem)
    residual : max KKT violation, scaled by max(|b|, |W lam|) (about 1e-16 when solved)
    active : (n,) int8, -1 at lower bound, 0 free, +1 at upper bound
    """

    lam: NDArray[np.float64]
    w: NDArray[np.float64]
    status: str
    sweeps: int
    iterations: int
    method: str
    residual: float
    active: NDArray[np.int8]

    @property
    def solved(self) -> bool:
        return self.status == "solved"


@numba.njit(cache=True)
def _pgs(W, b, lo, hi, lam, max_sweeps, tol):  # pragma: no cover - compiled
    n = b.size
    w = W @ lam + b
    scale = 0.0
    for i in range(n):
        scale = max(scale, abs(b[i]))
    sweeps = 0
    for _ in range(max_sweeps):
        sweeps += 1
        change = 0.0
        for i in range(n):
            new = lam[i] - w[i] / W[i, i]
            if new < lo[i]:
                new = lo[i]
            elif new > hi[i]:
                new = hi[i]
            d = new - lam[i]
            if d != 0.0:
                lam[i] = new
                for j in range(n):
                    w[j] += d * W[j, i]
                change = max(change, abs(d) * W[i, i])
        if change <= tol * scale:
            break
    return sweeps


@numba.njit(cache=True)
def _solve_free(W, b, lam, state):  # pragma: no cover - compiled
    """Set lam on the free set to the minimiser with the other entries fixed."""
    n = b.size
    nf = 0
    for i in range(n):
        if state[i] == 0:
            nf += 1
    if nf == 0:
        return
    idx = np.empty(nf, dtype=np.int64)
    k = 0
    for i in range(n):
        if state[i] == 0:
            idx[k] = i
            k += 1
    A = np.empty((nf, nf))
    rhs = np.empty(nf)
    for a in range(nf):
        i = idx[a]
        s = -b[i]
        for j in range(n):
            if state[j] != 0:
                s -= W[i, j] * lam[j]
        rhs[a] = s
        for c in range(nf):
            A[a, c] = W[i, idx[c]]
    x = np.linalg.solve(A, rhs)
    for a in range(nf):
        lam[idx[a]] = x[a]


@numba.njit(cache=True)
def _pdas(W, b, lo, hi, lam, state, max_iter):  # pragma: no cover - compiled
    """Primal-dual active set from lam. Returns iterations, or -iterations if not converged."""
    diag = np.diag(W).copy()
    for it in range(1, max_iter + 1):
        w = W @ lam + b
        changed = _set_update(diag, w, lo, hi, lam, state) or it == 1
        if not changed:
            return it - 1
        _solve_free(W, b, lam, state)
    return -max_iter


@numba.njit(cache=True)
def _primal_active_set(W, b, lo, hi, lam, state, max_iter):  # pragma: no cover - compiled
    """Primal active-set method from a feasible lam (finite; objective decreases)."""
    n = b.size
    for i in range(n):
        lam[i] = min(max(lam[i], lo[i]), hi[i])
        if lam[i] == lo[i]:
            state[i] = -1
        elif lam[i] == hi[i]:
            state[i] = 1
        else:
            state[i] = 0
    target = lam.copy()
    for it in range(1, max_iter + 1):
        target[:] = lam
        _solve_free(W, b, target, state)
        alpha = 1.0
        block = -1
        for i in range(n):
            if state[i] != 0:
                continue
            d = target[i] - lam[i]
            if d < 0.0 and target[i] < lo[i]:
                a = (lo[i] - lam[i]) / d
                if a < alpha:
                    alpha, block = a, i
            elif d > 0.0 and target[i] > hi[i]:
                a = (hi[i] - lam[i]) / d
                if a < alpha:
                    alpha, block = a, i
        for i in range(n):
            if state[i] == 0:
                lam[i] += alpha * (target[i] - lam[i])
        if block >= 0:
            if target[block] < lo[block]:
                lam[block], state[block] = lo[block], -1
            else:
                lam[block], state[block] = hi[block], 1
            continue
        w = W @ lam + b
        worst, worst_i = 0.0, -1
        for i in range(n):
            if lo[i] == hi[i]:
                continue
            if state[i] == -1 and -w[i] > worst:
                worst, worst_i = -w[i], i
            elif state[i] == 1 and w[i] > worst:
                worst, worst_i = w[i], i
        scale = 1e-13 * (np.max(np.abs(b)) + 1e-300)
        if worst_i < 0 or worst <= scale:
            return it
        state[worst_i] = 0
    return -max_iter


@numba.njit(cache=True)
def _kkt_violation(W_lam, b, lo, hi, lam, w):  # pragma: no cover - compiled
    """Scaled KKT residual (see ``_kkt_residual``); ``W_lam`` = W lam.  Infinite when any of
    lam, w, W lam is not finite (a NaN compares false and would pass every test below)."""
    n = b.size
    for i in range(n):
        if not (np.isfinite(lam[i]) and np.isfinite(w[i]) and np.isfinite(W_lam[i])):
            return np.inf
    scale = 1e-300
    for i in range(n):
        scale = max(scale, abs(b[i]), abs(W_lam[i]))
    worst = 0.0
    bound = 0.0
    for i in range(n):
        mag = max(abs(lam[i]), 1e-300)
        free = lam[i] > lo[i] + 1e-14 * mag and lam[i] < hi[i] - 1e-14 * mag
        if free:
            v = abs(w[i])
        elif lo[i] < hi[i]:
            if abs(lam[i] - lo[i]) <= abs(lam[i] - hi[i]):
                v = max(-w[i], 0.0)
            else:
                v = max(w[i], 0.0)
        else:
            v = 0.0
        worst = max(worst, v)
        out = max(lo[i] - lam[i], lam[i] - hi[i], 0.0)
        if out > 0.0:
            bound = max(bound, out / max(abs(hi[i] - lo[i]), 1e-300))
    return max(worst / scale, bound)


def _vector(x: ArrayLike, n: int) -> NDArray:
    """x as a contiguous float (n,) array (a scalar broadcast)."""
    if isinstance(x, np.ndarray) and x.dtype == np.float64 and x.shape == (n,):
        return x if x.flags.c_contiguous else np.ascontiguousarray(x)
    return np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=float), (n,)))


def _kkt_residual(W: NDArray, b: NDArray, lo: NDArray, hi: NDArray, lam: NDArray,
                  w: NDArray) -> float:
    """Max KKT violation of (lam, w), scaled by max(|b|, |W lam|) (bounds by their width)."""
    return float(_kkt_violation(W @ lam, b, lo, hi, lam, w))


@numba.njit(cache=True)
def _set_update(diag, w, lo, hi, lam, state):  # pragma: no cover - compiled
    """One primal-dual active-set rule: new state from lam - w / W_ii; lam put on its bounds.

    Returns whether the state changed.
    """
    changed = False
    for i in range(lam.size):
        new = 0
        if lo[i] == hi[i]:
            new = -1
        else:
            trial = lam[i] - w[i] / diag[i]
            if trial <= lo[i]:
                new = -1
            elif trial >= hi[i]:
                new = 1
        if new != state[i]:
            changed = True
            state[i] = new
        if new == -1:
            lam[i] = lo[i]
        elif new == 1:
            lam[i] = hi[i]
    return changed


@numba.njit(cache=True)
def _exactly_symmetric(W):  # pragma: no cover - compiled
    """W == W^T entry for entry (a NaN is unequal to itself, as in ``np.array_equal``),
    stopping at the first pair that differs."""
    n = W.shape[0]
    for i in range(n):
        for j in range(i + 1):
            if W[i, j] != W[j, i]:
                return False
    return True


@numba.njit(cache=True)
def _cached_round(W, src, b, r, lo, hi, lam, state, diag, inv, primal,
                  symmetric, products):  # pragma: no cover
    """Solve the free set with ``inv`` (see ``FactorCache``), then one active-set update.

    ``primal`` False: ``inv`` = (W_FF)^{-1}, F the free set; True: ``inv`` = (src_AA)^{-1},
    A the set at a bound, ``src`` = W^{-1} and ``r`` = W^{-1} b.  w = W lam + b is summed
    column by column (a loop the compiler vectorises); for a symmetric W column j is read as
    row j (the same numbers, contiguous in memory: a strided column costs a cache miss per
    entry once W outgrows the cache).  ``products`` (the dual form with a free set): t = W
    lam_A by one BLAS product instead of gathering W_FA, lam_F = inv (-(b + t)_F), w = b + t
    + W_AF lam_F by rows (the same sums in another order: ``_PRODUCTS_MIN_N``).  Returns
    (changed, w).
    """
    n = b.size
    nf = 0
    for i in range(n):
        if state[i] == 0:
            nf += 1
    free_idx = np.empty(nf, dtype=np.int64)
    at_idx = np.empty(n - nf, dtype=np.int64)
    kf, ka = 0, 0
    for i in range(n):
        if state[i] == 0:
            free_idx[kf] = i
            kf += 1
        else:
            at_idx[ka] = i
            ka += 1
            lam[i] = lo[i] if state[i] == -1 else hi[i]
    na = n - nf
    if nf > 0 and products and not primal:
        for f in range(nf):
            lam[free_idx[f]] = 0.0
        t = W @ lam
        rhs = np.empty(nf)
        for f in range(nf):
            i = free_idx[f]
            rhs[f] = -(b[i] + t[i])
        x = inv @ rhs
        for f in range(nf):
            lam[free_idx[f]] = x[f]
        if symmetric:
            w = b + t
            for f in range(nf):
                i = free_idx[f]
                xf = x[f]
                if xf != 0.0:
                    for k in range(n):
                        w[k] += W[i, k] * xf
        else:
            w = W @ lam + b
        return _set_update(diag, w, lo, hi, lam, state), w
    if nf > 0:
        if primal:
            rhs = np.empty(na)
            for a in range(na):
                i = at_idx[a]
                rhs[a] = lam[i] + r[i]
            wa = np.zeros(na)
            for a in range(na):
                s = 0.0
                for c in range(na):
                    s += inv[a, c] * rhs[c]
                wa[a] = s
            for f in range(nf):
                i = free_idx[f]
                s = -r[i]
                for a in range(na):
                    s += src[i, at_idx[a]] * wa[a]
                lam[i] = s
        else:
            rhs = np.empty(nf)
            for f in range(nf):
                i = free_idx[f]
                s = -b[i]
                for a in range(na):
                    j = at_idx[a]
                    s -= W[i, j] * lam[j]
                rhs[f] = s
            for f in range(nf):
                s = 0.0
                for c in range(nf):
                    s += inv[f, c] * rhs[c]
                lam[free_idx[f]] = s
    w = b.copy()
    for j in range(n):
        lj = lam[j]
        if lj != 0.0:
            if symmetric:
                for i in range(n):
                    w[i] += W[j, i] * lj
            else:
                for i in range(n):
                    w[i] += W[i, j] * lj
    return _set_update(diag, w, lo, hi, lam, state), w


FACTOR_BYTES = 2e8
"""Default memory bound of a ``FactorCache``'s kept inverses (bytes), for W up to 50 MB."""

FACTOR_W_MULTIPLE = 4.0
"""For a larger W the bound is this many times W's bytes (n = 5000: 800 MB, 12 of the
2500 x 2500 blocks of a half-stuck fault)."""

FACTOR_MAX_ENTRIES = 32
"""Default number of sets whose inverses a ``FactorCache`` keeps."""


def _default_factor_bytes(n: int) -> float:
    """``FactorCache``'s default ``max_bytes`` for an n x n W."""
    return max(FACTOR_BYTES, FACTOR_W_MULTIPLE * 8 * n * n)


def factor_cache_bytes(n: int) -> float:
    """Most bytes of inverses a default ``FactorCache`` of an n x n W with its inverse known
    keeps (an a priori bound for ``sim.loop_memory``).

    With W^{-1} known each kept inverse is of the smaller of the free and the bound set
    (``FactorCache.block_inverse``), at most (n / 2)^2 numbers; the cache keeps at most
    ``FACTOR_MAX_ENTRIES`` of them and drops the oldest beyond ``max_bytes``, except the one
    just computed.

    Parameters
    ----------
    n : int
        The size of W.

    Returns
    -------
    float
    """
    block = 8.0 * (n // 2) ** 2
    return min(FACTOR_MAX_ENTRIES * block, max(_default_factor_bytes(n), block))


class KeptBlocks:
    """Factorised blocks kept per key, least recently used dropped first, within
    ``max_entries`` blocks and ``max_bytes`` (the bytes of each entry's first array).

    The bookkeeping shared by ``FactorCache`` and ``sim.lcp_operator.BlockFactors``:
    ``_take`` a kept entry (None if absent), ``_keep`` it again or a new one (``fresh``:
    counted in ``factorisations`` and its bytes, the oldest dropped until both bounds hold).
    """

    def __init__(self, max_entries: int, max_bytes: float) -> None:
        self._entries: dict = {}
        self._bytes = 0.0
        self.max_entries = max_entries
        self.max_bytes = max_bytes
        self.factorisations = 0

    def _take(self, key: object) -> tuple | None:
        return self._entries.pop(key, None)

    def _keep(self, key: object, hit: tuple, fresh: bool) -> None:
        if fresh:
            self.factorisations += 1
            self._bytes += hit[0].nbytes
            while self._entries and (len(self._entries) >= self.max_entries
                                     or self._bytes > self.max_bytes):
                self._bytes -= self._entries.pop(next(iter(self._entries)))[0].nbytes
        self._entries[key] = hit


class FactorCache(KeptBlocks):
    """Inverses of the free-set systems of box LCPs with one matrix W, kept per set.

    For the free set F (and A, the entries at a bound) the finisher needs (W_FF)^{-1} or, when
    W^{-1} is known (``inverse``, the theta step's What) and A is the smaller set,
    (What_AA)^{-1} (module docstring); each is computed once per set and kept.

    Parameters
    ----------
    W : (n, n) the LCP matrix (symmetric positive definite, or with a positive definite
        symmetric part)
    inverse : (n, n) or None
        W^{-1} when known.
    max_entries : sets kept (least recently used dropped first)
    max_bytes : memory bound of the kept inverses (None: ``FACTOR_BYTES`` of them, at least
        ``FACTOR_W_MULTIPLE`` times W's own: a bound fixed in bytes would keep ever fewer of the
        larger systems' blocks, and at n = 5000 it kept only 2-4 of the 2500 x 2500 inverses
        that consecutive LCPs share, so that each LCP inverted afresh)
    symmetric : True when the caller knows W to be exactly symmetric (W == W^T bit for bit,
        as ``sim.timestepping.step.StepOperator`` builds it); None tests it
    """

    def __init__(self, W: NDArray, inverse: NDArray | None = None, *,
                 max_entries: int = FACTOR_MAX_ENTRIES, max_bytes: float | None = None,
                 symmetric: bool | None = None) -> None:
        self.W = np.ascontiguousarray(W, dtype=float)
        self.inverse = None if inverse is None else np.ascontiguousarray(inverse, dtype=float)
        self.diag = np.ascontiguousarray(np.diag(self.W))
        self.symmetric = bool(_exactly_symmetric(self.W)) if symmetric is None else symmetric
        super().__init__(max_entries, _default_factor_bytes(self.W.shape[0])
                         if max_bytes is None else max_bytes)

    def block_inverse(self, state: NDArray) -> tuple[NDArray, bool]:
        """(inverse, primal) for the free set of ``state`` (computed once per set).

        A block of at least ``_UPDATE_MIN`` rows whose index set differs from that of a kept
        block of the same kind in a few entries (at most ``k // 8``, 16) is obtained from
        it by a block (rank-d) update, O(k^2 d) instead of an O(k^3) inverse: in a closed
        loop the stuck set of consecutive LCPs with one W usually changes by a few elements.
        An update of an update counts a generation; after ``_UPDATE_GENERATIONS`` the block
        is inverted afresh (the caller's KKT check catches any loss of accuracy).
        """
        free = state == 0
        key = free.tobytes()
        hit = self._take(key)
        fresh = hit is None
        if fresh:
            nf = int(np.count_nonzero(free))
            primal = self.inverse is not None and free.size - nf < nf
            idx = np.flatnonzero(~free if primal else free)
            source = self.inverse if primal else self.W
            hit = self._updated(source, idx, primal)
            if hit is None:
                block = source[np.ix_(idx, idx)]
                inverse = (_spd_inverse(block) if self.symmetric and idx.size >= _SPD_MIN
                           else np.linalg.inv(block) if idx.size else np.zeros((0, 0)))
                hit = (inverse, primal, idx, 0)
        self._keep(key, hit, fresh)
        return hit[0], hit[1]

    def _updated(self, source: NDArray, idx: NDArray, primal: bool
                 ) -> tuple[NDArray, bool, NDArray, int] | None:
        """The inverse of ``source[idx, idx]`` by updating the closest kept block, or None."""
        if idx.size < _UPDATE_MIN:
            return None
        best = None
        # a large block (>= _SPD_MIN) looks at every kept block and takes up to k / 8 changes
        # (an update of d rows costs about 4 k^2 d against k^3 afresh); smaller ones keep the
        # baseline rule (the last four kept, at most 16 changes)
        large = idx.size >= _SPD_MIN
        limit = idx.size // 8 if large else min(16, idx.size // 8)
        kept_blocks = list(self._entries.values())
        for inverse, kind, old, generation in (kept_blocks if large else kept_blocks[-4:]):
            if kind != primal or generation >= _UPDATE_GENERATIONS or old.size < _UPDATE_MIN:
                continue
            removed = ~np.isin(old, idx, assume_unique=True)
            added = idx[~np.isin(idx, old, assume_unique=True)]
            d = int(np.count_nonzero(removed)) + added.size
            if d <= limit and (best is None or d < best[0]):
                best = (d, inverse, old, removed, added, generation)
        if best is None:
            return None
        _, B, old, removed, added, generation = best
        keep = ~removed
        kept = old[keep]
        inv_kk = B[np.ix_(keep, keep)]
        if removed.any():
            # the inverse of a principal submatrix from the inverse of the whole
            inv_kk -= B[np.ix_(keep, removed)] @ np.linalg.solve(B[np.ix_(removed, removed)],
                                                                B[np.ix_(removed, keep)])
        if added.size:
            # bordering with the added rows and columns (Schur complement S)
            ai_c = inv_kk @ source[np.ix_(kept, added)]
            d_ai = source[np.ix_(added, kept)] @ inv_kk
            s_inv = np.linalg.inv(source[np.ix_(added, added)]
                                  - source[np.ix_(added, kept)] @ ai_c)
            top = np.hstack([inv_kk + ai_c @ (s_inv @ d_ai), -ai_c @ s_inv])
            full = np.vstack([top, np.hstack([-s_inv @ d_ai, s_inv])])
            order = np.argsort(np.concatenate([kept, added]), kind="stable")
            inv_kk = full[np.ix_(order, order)]
        return inv_kk, primal, idx, generation + 1


_SPD_MIN = 512
"""Smallest free-set block of a symmetric W inverted through its Cholesky factor
(``_spd_inverse``, about half the flops of ``numpy.linalg.inv``'s LU: 0.33 against 0.72 CPU s
at 2000); smaller blocks keep their baseline arithmetic."""


def _spd_inverse(block: NDArray) -> NDArray:
    """The inverse of a symmetric positive definite block by LAPACK's dpotrf + dpotri,
    exactly symmetric; ``numpy.linalg.inv`` when the Cholesky factorisation fails."""
    factor, info = lapack.dpotrf(block, lower=False, clean=False)
    if info == 0:
        inverse, info = lapack.dpotri(factor, lower=False)
    if info != 0:
        return np.linalg.inv(block)
    lower = np.tril_indices(block.shape[0], -1)
    inverse[lower] = inverse.T[lower]
    return inverse


_UPDATE_MIN = 64
"""Smallest block that ``FactorCache`` updates instead of inverting (below it an inverse is
cheap, and small systems keep their exact baseline arithmetic)."""

_UPDATE_GENERATIONS = 16
"""Updates of updates before a block is inverted afresh."""

_EMPTY = np.zeros((0, 0))

_PRODUCTS_MIN_N = 200
"""Smallest LCP whose dual rounds take W lam_A as one BLAS product (``_cached_round``): at
n = 2500 a round on a free set of 500-1250 entries costs 4.8-7.3 ms instead of 6.6-10.5 ms;
smaller LCPs (the 10 x 10 fault's) keep their baseline arithmetic bit for bit (the same
threshold as ``sim.timestepping.step.MODAL_MIN_N``)."""

_CACHED_ROUNDS = 25
"""Primal-dual rounds of the cached finisher before the primal active-set method takes over."""


def _finish(cache: FactorCache, b: NDArray, lo: NDArray, hi: NDArray, lam: NDArray,
            state: NDArray, max_iter: int, trusted: bool,
            r: NDArray | None) -> tuple[int, NDArray]:
    """Primal-dual active set from (lam, state) with the cache's block inverses.

    ``trusted``: the first solve uses ``state`` as given (the active set of a previous
    solution), else the first active-set update comes from lam.  Returns (iterations, w),
    iterations negative when not converged.
    """
    W, src = cache.W, cache.inverse
    if not trusted:
        w = W @ lam + b
        _set_update(cache.diag, w, lo, hi, lam, state)
    seen: set[bytes] = set()
    for it in range(1, max_iter + 1):
        key = state.tobytes()
        if key in seen:
            break  # the primal-dual rule cycles (degenerate): the primal method finishes
        seen.add(key)
        inv, primal = cache.block_inverse(state)
        if primal and r is None:
            r = src @ b
        changed, w = _cached_round(W, src if primal else _EMPTY, b, r if primal else b, lo,
                                   hi, lam, state, cache.diag, inv, primal, cache.symmetric,
                                   b.size >= _PRODUCTS_MIN_N)
        if not changed:
            return it, w
    return -len(seen), W @ lam + b


def solve_box_lcp(W: ArrayLike, b: ArrayLike, lo: ArrayLike, hi: ArrayLike,
                  x0: ArrayLike | None = None, *, max_sweeps: int = 30,
                  sweep_tol: float = 1e-6, max_iter: int | None = None,
                  tol: float = 1e-9, factors: FactorCache | None = None,
                  active0: ArrayLike | None = None, inverse_b: NDArray | None = None,
                  ) -> LCPResult:
    """Solve the box LCP ``w = W lam + b``, ``lo <= lam <= hi`` exactly (to rounding).

    Parameters
    ----------
    W : (n, n) symmetric positive definite
    b : (n,)
    lo, hi : (n,) bounds with lo <= hi (infinite values allowed; lo == hi fixes the entry)
    x0 : (n,) or None
        Warm start (e.g. the previous step's forces); projected onto the box.
    max_sweeps, sweep_tol : projected Gauss-Seidel budget before the exact finisher
    max_iter : finisher iterations (default 2 n + 10)
    tol : the scaled KKT residual below which the result is reported ``solved``
    factors : FactorCache of this W, or None
        Keeps the finisher's factorisations per set for the next LCP with the same W
        (``factors.W`` is used; ``W`` may then be the same array).
    active0 : (n,) int or None
        The active set (-1 / 0 / +1) of a previous solution: the finisher starts from it
        without projected Gauss-Seidel sweeps.
    inverse_b : (n,) or None
        W^{-1} b when the caller knows it (with ``factors`` holding W^{-1}); else computed
        when needed.

    Returns
    -------
    LCPResult
    """
    W = factors.W if factors is not None else np.ascontiguousarray(W, dtype=float)
    b = np.ascontiguousarray(b, dtype=float).reshape(-1)
    n = b.size
    lo = _vector(lo, n)
    hi = _vector(hi, n)
    if W.shape != (n, n):
        raise ValueError(f"W: expected shape ({n}, {n}) to match b, got {W.shape}")
    if not np.all(np.isfinite(b)):
        i = int(np.argmin(np.isfinite(b)))
        raise ValueError(f"b: expected finite entries, element {i} is {b[i]}")
    if np.any(lo > hi):
        i = int(np.argmax(lo > hi))
        raise ValueError(f"lo, hi: expected lo <= hi, element {i} has {lo[i]:g} > {hi[i]:g}")
    if n == 0:
        empty = np.zeros(0)
        return LCPResult(empty, empty, "solved", 0, 0, "pdas", 0.0, np.zeros(0, np.int8))
    lam = np.zeros(n) if x0 is None else np.array(x0, dtype=float).reshape(n)
    lam = np.minimum(np.maximum(lam, lo), hi)
    lam = np.where(np.isfinite(lam), lam, 0.0)
    max_iter = 2 * n + 10 if max_iter is None else max_iter
    cache = factors if factors is not None else FactorCache(W)
    trusted = active0 is not None
    if trusted:
        state = np.array(active0, dtype=np.int64).reshape(n)
        state[(state == -1) & ~np.isfinite(lo)] = 0
        state[(state == 1) & ~np.isfinite(hi)] = 0
        sweeps = 0
    else:
        sweeps = _pgs(W, b, lo, hi, lam, max_sweeps, sweep_tol) if max_sweeps > 0 else 0
        state = np.zeros(n, dtype=np.int64)
    start = lam.copy()
    iters, w = _finish(cache, b, lo, hi, lam, state, min(max_iter, _CACHED_ROUNDS), trusted,
                       inverse_b)
    method = "pdas"
    res = float(_kkt_violation(w - b, b, lo, hi, lam, w)) if iters >= 0 else np.inf
    if not res <= tol:
        lam = start
        state[:] = 0
        if cache.symmetric:
            more = _primal_active_set(W, b, lo, hi, lam, state, 4 * max_iter)
            method = "primal_active_set"
        else:
            sweeps += _pgs(W, b, lo, hi, lam, 50 * max(max_sweeps, 20), 1e-12)
            more = _pdas(W, b, lo, hi, lam, state, max_iter)
        iters = abs(iters) + abs(more)
        w = W @ lam + b
        res = _kkt_residual(W, b, lo, hi, lam, w)
    status = "solved" if res <= tol else "failed"
    return LCPResult(lam=lam, w=w, status=status, sweeps=int(sweeps), iterations=int(abs(iters)),
                     method=method, residual=float(res), active=state.astype(np.int8))


def solve_warm(factors: FactorCache, b: NDArray, lo: NDArray, hi: NDArray, x0: NDArray | None,
               active0: NDArray, inverse_b: NDArray | None = None,
               tol: float = 1e-9) -> LCPResult:
    """``solve_box_lcp`` from a known active set, for callers that pass valid arrays.

    ``b``, ``lo``, ``hi`` contiguous float (n,) with finite ``lo <= hi`` (no checks);
    ``active0`` the active set of a previous solution.  The cached finisher starts from it;
    should it not close the problem, the general ``solve_box_lcp`` (from ``x0``) does.
    """
    n = b.size
    lam = np.zeros(n)
    state = active0.astype(np.int64)
    iters, w = _finish(factors, b, lo, hi, lam, state, _CACHED_ROUNDS, True, inverse_b)
    if iters >= 0:
        res = float(_kkt_violation(w - b, b, lo, hi, lam, w))
        if res <= tol:
            return LCPResult(lam=lam, w=w, status="solved", sweeps=0, iterations=iters,
                             method="pdas", residual=res, active=state.astype(np.int8))
    return solve_box_lcp(factors.W, b, lo, hi, x0, factors=factors, inverse_b=inverse_b,
                         tol=tol)


def warm_up() -> float:
    """Compile (or load from numba's cache) every kernel of this module; returns the seconds.

    The integrators call it before they start their wall clock, so that ``wall_s`` never
    includes compilation; the first call in a process pays the time, later calls return 0.
    """
    global _WARM
    if _WARM:
        return 0.0
    import time

    start = time.perf_counter()
    W = np.array([[2.0, 0.5], [0.5, 1.0]])
    b = np.array([1.0, -3.0])
    lo, hi = -np.ones(2), np.ones(2)
    lam, state = np.zeros(2), np.zeros(2, dtype=np.int64)
    _pgs(W, b, lo, hi, lam.copy(), 2, 1e-6)
    _pdas(W, b, lo, hi, lam.copy(), state.copy(), 4)
    _primal_active_set(W, b, lo, hi, lam.copy(), state.copy(), 4)
    _set_update(np.diag(W).copy(), b, lo, hi, lam.copy(), state.copy())
    _kkt_violation(b, b, lo, hi, lam, b)
    _exactly_symmetric(W)
    for products, symmetric in ((False, True), (True, True), (True, False)):
        _cached_round(W, _EMPTY, b, b, lo, hi, lam.copy(), state.copy(), np.diag(W).copy(),
                      np.linalg.inv(W), False, symmetric, products)
    _cached_round(W, np.linalg.inv(W), b, b, lo, hi, lam.copy(), state.copy(),
                  np.diag(W).copy(), np.zeros((0, 0)), True, False, False)
    _WARM = True
    return time.perf_counter() - start


_WARM = False
