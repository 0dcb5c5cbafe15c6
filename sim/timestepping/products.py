"""The theta step's matrices as products, for loops whose dense step matrices do not fit.

``step.StepOperator`` keeps W = (M + theta h D + theta^2 h^2 K B)^{-1} and What = W^{-1} as
n x n arrays per step size, plus the friction LCP's block inverses (``sim.lcp.FactorCache``):
at n = 10,000 each is 800 MB.  ``ProductStepOperator`` keeps only the modal decomposition of
(M, K, D) (``step.modal_spectrum``: the eigenvectors V of M^(-1/2) K M^(-1/2), one n x n array
shared by the plant and the observer when M = m I) and gives, per (h, theta),
``StepProducts``:

* ``W @ x = Q diag(1 / g) Q^T x`` with Q = M^(-1/2) V (g = 1 + theta h gamma + theta^2 h^2
  lambda) applied as its factors, corrected by
  Woodbury for the observer's low-rank terms (output injection in the damping, the coupling
  B = I - lambda1 L1 C_m): ``W = W0 - W0 U (I + V W0 U)^{-1} V W0`` with What = What0 + U V;
* ``What x = M x + theta h (D x + U_d V_d x) + theta^2 h^2 (K x + K B_lr x)`` from the
  matrices of the model, as the dense operator forms What;
* ``diag(W)`` for the active-set rule.

The friction LCP then runs on these products (``sim.lcp_operator``) and the slip-dependent
Newton of ``step.theta_step`` by Krylov iterations on What's principal blocks.  The step is the
same scheme as the dense one, solved to the accuracy criterion of ``sim.lcp_operator`` instead
of to rounding.
"""

from __future__ import annotations

import ctypes
import weakref
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim.lcp_operator import BlockFactors, SetSolutions

__all__ = ["LowRank", "ModalProducts", "ModalRows", "ProductStepOperator"]

_DIAG_ROWS = 1024
"""Rows of V per block when diag(W) is summed (a block of V^2 instead of an n x n one)."""

_BLOCK_COLUMNS = 1024
"""Columns of V per pass when a block of W is formed (k x 1024 at a time, never k x n)."""

ROWS_FRACTION = 0.5
"""Bytes of the rows V_I kept per operator (``ModalRows``), as a fraction of V's: 400 MB at
n = 10,000, a set of 5000 elements or several smaller ones."""

ROWS_POOL_FRACTION = 1.0
"""Bytes of the buffers the gathers of ``ModalRows`` write into (the kept rows among them),
as a fraction of V's."""


class ModalRows:
    """The rows V_I of the modal basis for the sets the LCP solves on, kept per set (LRU).

    A principal block's product ``W_II x = S_I V_I diag(1 / g) V_I^T S_I x`` through V_I
    costs 2 k n flops for a set of k elements instead of the 2 n^2 of a product with W, and
    the rows do not depend on the step size: one gather serves every step size and both of
    W and What.  At most ``ROWS_FRACTION`` of V's bytes are kept; a larger set is gathered
    for each use.

    Gathers write into buffers whose rows nobody uses any more (evicted, and no array,
    view or closure of a caller left on them, ``_Buffer``) before new memory is taken, up to
    ``ROWS_POOL_FRACTION`` of V's bytes in all (a new buffer has an eighth more rows than
    its set, for the next, slightly larger sets): at n = 10,000 a set's rows are 160-360 MB,
    and on this machine's virtual memory a first touch of fresh pages costs about 2.5 s per
    GB, 20-40 x the gather itself (docs/simulator.md, "Step matrices as products").
    """

    def __init__(self, V: NDArray) -> None:
        self._V = V
        self._kept: dict[bytes, NDArray] = {}
        self._bytes = 0
        self.max_bytes = ROWS_FRACTION * V.nbytes
        self.pool_bytes = ROWS_POOL_FRACTION * V.nbytes
        self._buffers: list[NDArray] = []

    def __call__(self, idx: NDArray) -> NDArray:
        """V[idx] (k, n), C-contiguous."""
        key = idx.tobytes()
        rows = self._kept.pop(key, None)
        if rows is None:
            rows = self._gather(idx)
            if rows.nbytes > self.max_bytes:
                return rows
            self._bytes += rows.nbytes
            while self._kept and self._bytes > self.max_bytes:
                self._bytes -= self._kept.pop(next(iter(self._kept))).nbytes
        self._kept[key] = rows
        return rows

    def _gather(self, idx: NDArray) -> NDArray:
        """V[idx] written into the smallest idle buffer it fits, else into a new buffer
        within ``pool_bytes`` (idle buffers released to make room), else a new array."""
        k = idx.size
        best = min((buf for buf in self._buffers if buf.idle() and len(buf.rows) >= k),
                   key=lambda buf: len(buf.rows), default=None)
        if best is None:
            row_bytes = self._V.shape[1] * self._V.itemsize
            capacity = min(self._V.shape[0], k + k // 8)  # room for slightly larger sets
            held = self._release(capacity * row_bytes)
            if held + capacity * row_bytes > self.pool_bytes:
                capacity = k
            if held + capacity * row_bytes > self.pool_bytes:
                return self._V[idx]
            best = _Buffer(np.empty((capacity, self._V.shape[1]), dtype=self._V.dtype))
            self._buffers.append(best)
        return best.lend(self._V, idx)

    def _release(self, need: int) -> int:
        """Drop idle buffers, smallest first, until ``need`` more bytes fit within
        ``pool_bytes``; the bytes the pool then holds."""
        held = sum(buf.rows.nbytes for buf in self._buffers)
        for buf in sorted((b for b in self._buffers if b.idle()), key=lambda b: len(b.rows)):
            if held + need <= self.pool_bytes:
                break
            self._buffers.remove(buf)
            held -= buf.rows.nbytes
        return held


class _Buffer:
    """Memory for ``ModalRows``'s gathers, lent to one set's rows at a time.

    The rows are handed out as an array on a ctypes view of the buffer (the loan): every
    numpy array made from them (views, transposes, a closure's reference) keeps the loan
    alive, so the buffer is idle exactly when the weak reference to its last loan is dead.
    """

    def __init__(self, rows: NDArray) -> None:
        self.rows = rows
        self._loan: weakref.ref | None = None

    def idle(self) -> bool:
        """No array of the last loan's rows left anywhere."""
        return self._loan is None or self._loan() is None

    def lend(self, V: NDArray, idx: NDArray) -> NDArray:
        """V[idx] written into the buffer's first rows, as a new loan."""
        k = idx.size
        np.take(V, idx, axis=0, out=self.rows[:k], mode="clip")
        loan = (ctypes.c_char * (k * self.rows.shape[1] * self.rows.itemsize)).from_buffer(
            self.rows)
        self._loan = weakref.ref(loan)
        return np.frombuffer(loan, dtype=self.rows.dtype).reshape(k, self.rows.shape[1])


SYMMETRY_RTOL = 1e-13
"""Relative tolerance of ``LowRank.symmetric_psd``: far below any asymmetry of a designed
injection, above the rounding of its least-squares test; CG's recurrences on an operator
this close to symmetric still meet ``KRYLOV_RTOL`` within the true-residual check."""


@dataclass(frozen=True)
class LowRank:
    """The n x n matrix ``scale * left @ right`` kept as its factors (rank <= k).

    ``left`` (n, k), ``right`` (k, n).  ``dense()`` forms it with the dense operator's
    arithmetic (``scale * (left @ right)``); ``@`` applies it to vectors.
    """

    left: NDArray[np.float64]
    right: NDArray[np.float64]
    scale: float = 1.0

    def dense(self) -> NDArray[np.float64]:
        """The n x n matrix (for the dense step operator)."""
        return self.scale * (self.left @ self.right)

    def __matmul__(self, x: NDArray) -> NDArray:
        """The product with a vector or (n, j) columns, through the factors."""
        return self.scale * (self.left @ (self.right @ x))

    def symmetric_psd(self, rtol: float = SYMMETRY_RTOL) -> bool:
        """Whether the matrix is ``U S U^T`` with U = ``left`` and S symmetric positive
        semidefinite, to ``rtol``: the observer's output injection M0 lambda2 L2 C_m when L2 =
        C_m^T Gamma (a passive injection; the benchmarks' averaged sensor), which leaves the
        step matrix W symmetric positive definite.

        ``left S = scale right^T`` is solved by least squares (k x k, nothing n x n): the
        matrix is then ``left S^T left^T``, accepted when the residual and S's skew part are
        within ``rtol`` of their norms and S's eigenvalues are above ``-rtol ||S||``.
        """
        target = self.scale * self.right.T
        size = float(np.linalg.norm(target))
        if size == 0.0:
            return True
        S = np.linalg.lstsq(self.left, target, rcond=None)[0]
        norm = float(np.linalg.norm(S))
        return bool(np.linalg.norm(target - self.left @ S) <= rtol * size
                    and np.linalg.norm(S - S.T) <= rtol * norm
                    and np.min(np.linalg.eigvalsh(0.5 * (S + S.T))) >= -rtol * norm)


class _Coupling:
    """B = I + low rank, applied to vectors (``theta_step``'s ``op.coupling @ v``)."""

    def __init__(self, update: LowRank) -> None:
        self.update = update

    def __matmul__(self, x: NDArray) -> NDArray:
        return x + self.update @ x


class ModalProducts:
    """W and What of one (h, theta) as products (module docstring); the ``StepProducts``
    protocol of ``sim.lcp_operator``."""

    def __init__(self, op: ProductStepOperator, h: float, theta: float) -> None:
        V, scale, lam, gamma = op.modal
        self.op = op
        self.n = V.shape[0]
        self.a, self.b = theta * h, theta**2 * h**2
        self.symmetric = op.symmetric
        self._V, self._scale = V, scale
        self._ginv = 1.0 / (1.0 + self.a * gamma + self.b * lam)
        diag = np.empty(self.n)
        for start in range(0, self.n, _DIAG_ROWS):
            rows = V[start:start + _DIAG_ROWS]
            diag[start:start + _DIAG_ROWS] = (rows * rows) @ self._ginv
        diag *= scale * scale
        left, right = op.inverse_update(self.a, self.b)
        self._low_rank = None
        if left.shape[1]:
            wu = self._base_times(left)
            cap = np.eye(left.shape[1]) + right @ wu
            # (W0 U (I + V W0 U)^{-1}, V, (V W0)^T = W0 V^T): W0 is symmetric
            self._low_rank = (wu @ np.linalg.inv(cap), right, self._base_times(right.T))
            diag -= np.einsum("ik,ik->i", self._low_rank[0], self._low_rank[2])
        self.diag = diag
        self.factors = op.factors
        self.solutions = op.solutions
        self.key = (h, theta)

    def _base_times(self, x: NDArray) -> NDArray:
        """W0 x = S V diag(1 / g) V^T S x, S = M^(-1/2) (the modal part)."""
        scale, ginv = ((self._scale, self._ginv) if x.ndim == 1
                       else (self._scale[:, None], self._ginv[:, None]))
        return scale * (self._V @ (ginv * (self._V.T @ (scale * x))))

    def __matmul__(self, x: NDArray) -> NDArray:
        y = self._base_times(x)
        if self._low_rank is not None:
            corrected, right, _ = self._low_rank
            y = y - corrected @ (right @ y)
        return y

    def block(self, idx: NDArray, inverse: bool) -> NDArray:
        """What[idx, idx] (``inverse``) or W[idx, idx] = Q_I diag(1 / g) Q_I^T (minus the
        Woodbury term's rows and columns I): 2 k^2 n flops, nothing n x n."""
        if inverse:
            return self.op.what_block(self.a, self.b, idx)
        block = np.zeros((idx.size, idx.size))
        V_I = self.op.rows(idx)
        for start in range(0, self.n, _BLOCK_COLUMNS):
            cols = slice(start, start + _BLOCK_COLUMNS)
            rows = V_I[:, cols]
            block += (rows * self._ginv[cols]) @ rows.T
        s = self._scale[idx]
        block *= s[:, None] * s[None, :]
        if self._low_rank is not None:
            corrected, _, vw = self._low_rank
            block -= corrected[idx] @ vw[idx].T
        return block

    def restricted_times(self, idx: NDArray, inverse: bool) -> Callable[[NDArray], NDArray]:
        """x_I -> What_II x_I (``inverse``) or W_II x_I through the rows V_I (``ModalRows``):
        ``S_I^-1 V_I diag(g) V_I^T S_I^-1`` for What0 (M + a D + b K in the modal basis),
        ``S_I V_I diag(1 / g) V_I^T S_I`` for W0, and the low-rank terms' rows and columns I
        (2 k n flops, nothing n x n)."""
        V_I = self.op.rows(idx)
        s = self._scale[idx]
        if inverse:
            outer, inner = 1.0 / s, 1.0 / self._ginv
            left, right = self.op.inverse_update(self.a, self.b)
            low = (left[idx], right[:, idx], 1.0) if left.shape[1] else None
        else:
            outer, inner = s, self._ginv
            low = None
            if self._low_rank is not None:
                corrected, _, vw = self._low_rank
                low = (corrected[idx], vw[idx].T, -1.0)

        def apply(x: NDArray) -> NDArray:
            y = outer * (V_I @ (inner * (V_I.T @ (outer * x))))
            if low is not None:
                y = y + low[2] * (low[0] @ (low[1] @ x))
            return y

        return apply

    def block_times(self, rows: NDArray, cols: NDArray, x: NDArray) -> NDArray:
        """W[rows, cols] x = S_R V_R diag(1 / g) V_C^T S_C x through the kept rows V_R
        (``ModalRows``) and a gather of V_C, minus the Woodbury term's rows R and columns C:
        (|R| + |C|) n flops instead of a product with W's 2 n^2."""
        y = self._ginv * (self._V[cols].T @ (self._scale[cols] * x))
        out = self._scale[rows] * (self.op.rows(rows) @ y)
        if self._low_rank is not None:
            corrected, _, vw = self._low_rank
            out -= corrected[rows] @ (vw[cols].T @ x)
        return out

    def inverse_times(self, x: NDArray) -> NDArray:
        """What x = M x + theta h G0 x + theta^2 h^2 K B x (``ProductStepOperator.what_times``)."""
        return self.op.what_times(self.a, self.b, x)


class ProductStepOperator:
    """The theta step's linear part as products (module docstring), ``StepOperator``'s
    interface for ``theta_step`` and ``PreparedStep``.

    Parameters
    ----------
    mass : (n, n) diagonal, positive
    stiffness, damping : (n, n) symmetric, the damping a function of M^(-1/2) K M^(-1/2)
        (the modal damping of the generated faults)
    coupling : LowRank or None
        B = I + coupling (the observer's I - lambda1 L1 C_m), None for the identity.
    damping_update : LowRank or None
        Added to the damping (the observer's output injection M0 lambda2 L2 C_m).
    modal : (V, M^(-1/2) diagonal, lambda, gamma) of (M, K, D) (``step.modal_spectrum``)
    cache_size : step sizes whose ``ModalProducts`` are kept
    """

    def __init__(self, mass: NDArray, stiffness: NDArray, damping: NDArray,
                 coupling: LowRank | None, damping_update: LowRank | None,
                 modal: tuple[NDArray, NDArray, NDArray, NDArray], cache_size: int = 8) -> None:
        self.mass = mass
        self.stiffness = stiffness
        self.damping = damping
        self._mass_diag = np.diag(mass).copy()
        self.modal = modal
        self.update = damping_update
        self.coupling_update = coupling
        self.coupling = None if coupling is None else _Coupling(coupling)
        self._k_left = None if coupling is None else stiffness @ coupling.left
        self.symmetric = coupling is None and (damping_update is None
                                               or damping_update.symmetric_psd())
        self._cache: dict[tuple[float, float], ModalProducts] = {}
        self._cache_size = cache_size
        self.factors = BlockFactors(self._mass_diag.size)
        self.solutions = SetSolutions()
        self.rows = ModalRows(modal[0])

    def mass_times(self, v: NDArray) -> NDArray:
        """M v (M diagonal)."""
        return self._mass_diag * v

    def inverse_update(self, a: float, b: float) -> tuple[NDArray, NDArray]:
        """(U, V) with What = What0 + U V: ``a`` the damping update, ``b`` K times the
        coupling's (k columns in all, none for the plant)."""
        n = self._mass_diag.size
        left, right = [np.zeros((n, 0))], [np.zeros((0, n))]
        if self.update is not None:
            left.append(a * self.update.scale * self.update.left)
            right.append(self.update.right)
        if self.coupling_update is not None:
            left.append(b * self.coupling_update.scale * self._k_left)
            right.append(self.coupling_update.right)
        return np.hstack(left), np.vstack(right)

    def _stiffness_coupled(self, x: NDArray) -> NDArray:
        """K B x."""
        y = self.stiffness @ x
        if self.coupling_update is not None:
            y = y + self.coupling_update.scale * (self._k_left @ (self.coupling_update.right
                                                                  @ x))
        return y

    def _damping_full(self, x: NDArray) -> NDArray:
        """(D + damping update) x."""
        y = self.damping @ x
        return y if self.update is None else y + self.update @ x

    def what_times(self, a: float, b: float, x: NDArray) -> NDArray:
        """(M + a (D + U_d V_d) + b K B) x."""
        m = self._mass_diag if x.ndim == 1 else self._mass_diag[:, None]
        return m * x + a * self._damping_full(x) + b * self._stiffness_coupled(x)

    def what_block(self, a: float, b: float, idx: NDArray) -> NDArray:
        """What[idx, idx] = (M + a (D + U_d V_d) + b K B)[idx, idx] from the model's arrays."""
        grid = np.ix_(idx, idx)
        block = a * self.damping[grid] + b * self.stiffness[grid]
        block[np.diag_indices(idx.size)] += self._mass_diag[idx]
        if self.update is not None:
            block += a * self.update.scale * (self.update.left[idx] @ self.update.right[:, idx])
        if self.coupling_update is not None:
            c = self.coupling_update
            block += b * c.scale * (self._k_left[idx] @ c.right[:, idx])
        return block

    def entry(self, h: float, theta: float) -> tuple[ModalProducts, ModalProducts,
                                                      ModalProducts]:
        """(W, What, LCP factors) for step h: one ``ModalProducts`` serving all three."""
        key = (float(h), float(theta))
        hit = self._cache.pop(key, None)
        if hit is None:
            hit = ModalProducts(self, h, theta)
            if len(self._cache) >= self._cache_size:
                self._cache.pop(next(iter(self._cache)))
        self._cache[key] = hit
        return hit, hit, hit

    def damping_times(self, h: float, theta: float, v: NDArray) -> NDArray:
        """G v with ``G = D + theta h K B``."""
        return self._damping_full(v) + theta * h * self._stiffness_coupled(v)
