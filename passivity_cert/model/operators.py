"""Linear operators for the fault's interaction matrix K_s: dense, block Toeplitz (FFT), H-matrix.

Every operator has ``shape``, ``kind``, ``accuracy`` (:class:`Accuracy`), ``memory_bytes``,
``matvec``, ``matmat``, ``diagonal`` and ``to_dense`` (small n only), so the certificate engine
and the simulator can take products with K^or = G f K_s (eq. Fe) without an n x n array:

- :class:`DenseOperator`: today's matrix (the reference, and the only kind below
  :data:`DENSE_LIMIT` elements unless asked otherwise);
- :class:`BlockToeplitzOperator`: a uniform planar grid.  The half-space is invariant under
  translation along strike, so K_s[(ix, iz), (jx, jz)] = T_{ix - jx}[iz, jz] (element index
  ``ix + iz nx``, :mod:`passivity_cert.model.kernel`): ``2 nx - 1`` dense ``nz`` x ``nz``
  blocks, products by FFT of a zero-padded circulant embedding along strike.  Exact: the
  blocks are the very cutde numbers of the dense matrix (``to_dense`` is bitwise equal) and a
  product differs from the exact one only by FFT rounding (:meth:`BlockToeplitzOperator.
  rounding_bound`);
- :class:`passivity_cert.model.hmatrix.HierarchicalOperator`: any mesh, cutde's ACA, with a
  stated tolerance and an a-posteriori error estimate on random probes.

:func:`choose_operator` picks the kind (``fault.operator = "auto" | "dense" | "fft" |
"hmatrix"``) and :func:`require_memory` refuses, before allocating, a grid whose operator would
not fit in the machine's memory (``/proc/meminfo``).  See ``docs/operators.md``.

The damping H^or = 2 zeta sqrt(m) sqrtm(K^or) (M = m I, eq. Fe) is a function of K: with a
structured K, K's products are exact but sqrtm(K) is neither block Toeplitz nor low rank;
its products need the modal form (eigenvectors of K) or a Krylov approximation of
sqrtm(K) x, which this module does not provide (``docs/operators.md``).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import scipy.fft
from numpy.typing import NDArray

from passivity_cert.model import hmatrix
from passivity_cert.model import kernel as _kernel
from passivity_cert.model.errors import ParameterError
from passivity_cert.model.operator_base import (
    AUTO,
    DENSE,
    EXACT,
    FFT,
    HMATRIX,
    OPERATOR_CHOICES,
    UNIT_ROUNDOFF,
    Accuracy,
    OperatorChoice,
    available_memory,
    format_bytes,
    require_memory_bytes,
)

__all__ = [
    "AUTO",
    "DENSE",
    "DENSE_LIMIT",
    "FFT",
    "HMATRIX",
    "OPERATOR_CHOICES",
    "Accuracy",
    "BlockToeplitzOperator",
    "DenseOperator",
    "KernelOperator",
    "OperatorChoice",
    "available_memory",
    "choose_operator",
    "fault_kernel_operator",
    "memory_estimate",
    "require_memory",
    "resolve_operator",
    "toeplitz_blocks",
]

DENSE_LIMIT = 2500
"""Largest grid ``auto`` keeps dense (the parameter set, certificate and simulator are dense)."""
DENSE_MODEL_MATRICES = 12
"""n x n float64 arrays alive at the peak of the dense fault model (K_s raw and symmetric,
K, H, nominal K0, H0, M, M0 and eigh's work; measured 608 MB peak RSS at n = 2500)."""


@runtime_checkable
class KernelOperator(Protocol):
    """The protocol every operator of this module satisfies (square, real)."""

    kind: str
    shape: tuple[int, int]
    accuracy: Accuracy

    @property
    def memory_bytes(self) -> int:
        """Bytes held by the operator's arrays."""

    def matvec(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """K x for x of shape (n,)."""

    def matmat(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """K X for X of shape (n, k)."""

    def diagonal(self) -> NDArray[np.float64]:
        """diag(K), shape (n,)."""

    def to_dense(self) -> NDArray[np.float64]:
        """K as an n x n array (small n only; checked against the memory available)."""


class DenseOperator:
    """An n x n matrix held as is (today's representation; the reference).

    Parameters
    ----------
    matrix : ndarray, shape (n, n)
        Kept by reference (not copied).
    """

    kind = DENSE

    def __init__(self, matrix: NDArray[np.float64]) -> None:
        matrix = np.asarray(matrix, dtype=float)
        if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1]:
            raise ValueError(f"expected a square matrix, got shape {matrix.shape}")
        self.matrix = matrix
        self.shape = matrix.shape
        self.accuracy = EXACT

    @property
    def memory_bytes(self) -> int:
        """Bytes of the matrix."""
        return int(self.matrix.nbytes)

    def matvec(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """K x."""
        return self.matrix @ np.asarray(x, dtype=float)

    def matmat(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """K X."""
        return self.matrix @ np.asarray(x, dtype=float)

    def diagonal(self) -> NDArray[np.float64]:
        """diag(K) (a copy)."""
        return np.diag(self.matrix).copy()

    def to_dense(self) -> NDArray[np.float64]:
        """The matrix itself."""
        return self.matrix


class BlockToeplitzOperator:
    """K[(ix, iz), (jx, jz)] = T_{ix - jx}[iz, jz]: Toeplitz along strike, dense down dip.

    Element index ``ix + iz nx`` (:func:`passivity_cert.model.kernel.element_centres`).
    Products embed the block Toeplitz matrix in a block circulant of length
    L = next_fast_len(2 nx - 1) along strike (zero padding) and multiply by real FFTs:
    ``(L/2 + 1)`` complex ``nz`` x ``nz`` products, O(nz^2 nx + nz nx log nx) per vector.

    Parameters
    ----------
    blocks : ndarray, shape (2 nx - 1, nz, nz)
        ``blocks[d + nx - 1]`` = T_d for strike offsets d = ix - jx in [-(nx - 1), nx - 1].

    Notes
    -----
    Memory: the blocks (8 (2 nx - 1) nz^2 bytes) and their spectra (16 (L/2 + 1) nz^2 bytes),
    O(nx nz^2) = O(n nz); at 100 x 100 about 32 MB against 800 MB dense.
    """

    kind = FFT

    def __init__(self, blocks: NDArray[np.float64]) -> None:
        blocks = np.asarray(blocks, dtype=float)
        if blocks.ndim != 3 or blocks.shape[1] != blocks.shape[2] or blocks.shape[0] % 2 != 1:
            raise ValueError(f"expected blocks of shape (2 nx - 1, nz, nz), got {blocks.shape}")
        self.nx = (blocks.shape[0] + 1) // 2
        self.nz = blocks.shape[1]
        n = self.nx * self.nz
        self.shape = (n, n)
        self.blocks = blocks
        self.accuracy = EXACT
        self.length = scipy.fft.next_fast_len(2 * self.nx - 1, real=True)
        circulant = np.zeros((self.length, self.nz, self.nz))
        circulant[:self.nx] = blocks[self.nx - 1:]                    # d = 0 .. nx - 1
        circulant[self.length - self.nx + 1:] = blocks[:self.nx - 1]  # d = -(nx - 1) .. -1
        self.spectra = scipy.fft.rfft(circulant, axis=0)
        self._spectral_norm = float(np.max(np.linalg.norm(self.spectra, axis=(1, 2))))

    @property
    def memory_bytes(self) -> int:
        """Bytes of the blocks and their spectra."""
        return int(self.blocks.nbytes + self.spectra.nbytes)

    def matvec(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """K x by FFT along strike."""
        return self.matmat(np.asarray(x, dtype=float)[:, None])[:, 0]

    def matmat(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """K X by FFT along strike; X of shape (n, k)."""
        x = np.asarray(x, dtype=float)
        if x.ndim != 2 or x.shape[0] != self.shape[0]:
            raise ValueError(f"expected an ({self.shape[0]}, k) array, got {x.shape}")
        k = x.shape[1]
        strike_major = x.reshape(self.nz, self.nx, k).transpose(1, 0, 2)   # [jx, jz, :]
        xhat = scipy.fft.rfft(strike_major, n=self.length, axis=0)
        yhat = np.matmul(self.spectra, xhat)
        y = scipy.fft.irfft(yhat, n=self.length, axis=0)[:self.nx]
        return np.ascontiguousarray(y.transpose(1, 0, 2)).reshape(self.shape[0], k)

    def diagonal(self) -> NDArray[np.float64]:
        """diag(K): diag(T_0) repeated along strike."""
        return np.repeat(np.diag(self.blocks[self.nx - 1]), self.nx)

    def to_dense(self) -> NDArray[np.float64]:
        """K assembled from the blocks (the same numbers; no arithmetic)."""
        require_memory_bytes(4 * 8 * self.shape[0] ** 2, "to_dense of the block Toeplitz "
                                                          "operator", "fault.operator")
        idx = np.arange(self.shape[0])
        ix, iz = idx % self.nx, idx // self.nx
        return self.blocks[ix[:, None] - ix[None, :] + self.nx - 1, iz[:, None], iz[None, :]]

    def frobenius_norm(self) -> float:
        """||K||_F = sqrt(sum_d (nx - |d|) ||T_d||_F^2)."""
        weights = self.nx - np.abs(np.arange(-(self.nx - 1), self.nx))
        return float(np.sqrt(np.sum(weights * np.sum(self.blocks**2, axis=(1, 2)))))

    def rounding_bound(self, x: NDArray[np.float64]) -> float:
        """First-order bound on ||fl(K x) - K x||_2 for the FFT product (2-norm).

        Forward and inverse real FFTs of length L each have relative 2-norm error at most
        about 5 log2(L) u (Higham, *Accuracy and Stability*, Thm 24.2, with the twiddle
        factors accurate to u), the spectra of the blocks the same, and each frequency's
        ``nz`` x ``nz`` product gamma_nz; with ||C_f||_2 <= ||C_f||_F the bound is

            (15 log2 L + nz + 2) u max_f ||C_f||_F ||x||_2,

        C_f the block spectra (max_f ||C_f||_2 is the 2-norm of the circulant embedding,
        >= ||K||_2).  A first-order rounding model (stated, tested against an extended
        precision product), not an enclosure.
        """
        factor = 15.0 * np.log2(self.length) + self.nz + 2.0
        return float(factor * UNIT_ROUNDOFF * self._spectral_norm
                     * np.linalg.norm(np.asarray(x, dtype=float)))


def toeplitz_blocks(nx: int, nz: int, length: float, depth: float, *, poisson: float = 0.25,
                    refine: int = 1, symmetric: bool = True,
                    offset: float = _kernel.DEFAULT_OFFSET, halfspace: bool = True
                    ) -> NDArray[np.float64]:
    """The generating blocks of the fault's K_s, without forming the n x n matrix.

    Same arguments as :func:`passivity_cert.model.kernel.interaction_matrix`.  The ``nz`` x
    ``n`` strike rows (:func:`passivity_cert.model.kernel.strike_rows`: ``nz n`` cutde
    evaluations, O(n) memory per evaluation) give T_d[iz, jz] = rows[iz, |d| + jz nx]; the
    symmetric part is (T_d + T_d^T) / 2, entry for entry the arithmetic of the dense path,
    so :meth:`BlockToeplitzOperator.to_dense` equals ``interaction_matrix`` bitwise.

    Returns
    -------
    ndarray, shape (2 nx - 1, nz, nz)
        ``blocks[d + nx - 1]`` = T_d.
    """
    rows = _kernel.strike_rows(int(nx), int(nz), float(length), float(depth), float(poisson),
                               int(refine), float(offset), bool(halfspace))
    positive = rows.reshape(nz, nz, nx).transpose(2, 0, 1)   # [d, iz, jz] = rows[iz, d + jz nx]
    if symmetric:
        positive = 0.5 * (positive + positive.transpose(0, 2, 1))
    if not np.all(np.diag(positive[0]) > 0):
        raise RuntimeError("cutde returned a non-positive self-stiffness; check the geometry")
    return np.ascontiguousarray(np.concatenate([positive[:0:-1], positive]))


def fault_kernel_operator(kind: str, nx: int, nz: int, length: float, depth: float, *,
                          poisson: float = 0.25, refine: int = 1, tolerance: float = 1e-6
                          ) -> KernelOperator:
    """The symmetric K_s (1/m) of a uniform ``nx`` x ``nz`` fault as an operator of ``kind``.

    Parameters
    ----------
    kind : {"dense", "fft", "hmatrix"}
        A resolved kind (see :func:`choose_operator`).
    nx, nz, length, depth, poisson, refine
        As :func:`passivity_cert.model.kernel.interaction_matrix`.
    tolerance : float
        ACA tolerance of the H-matrix (ignored by the exact kinds).

    Raises
    ------
    ParameterError
        ``fault.operator`` if the operator would not fit in memory (:func:`require_memory`).
    """
    require_memory(kind, nx, nz, refine=refine)
    if kind == DENSE:
        return DenseOperator(_kernel.interaction_matrix(nx, nz, length, depth,
                                                        poisson=poisson, refine=refine))
    if kind == FFT:
        return BlockToeplitzOperator(toeplitz_blocks(nx, nz, length, depth, poisson=poisson,
                                                     refine=refine))
    if kind == HMATRIX:
        edges = (np.linspace(0.0, length, nx + 1), np.linspace(0.0, depth, nz + 1))
        return hmatrix.HierarchicalOperator(hmatrix.planar_grid_mesh(*edges, refine=refine),
                                            poisson=poisson, tolerance=tolerance)
    raise ValueError(f"expected one of {DENSE!r}, {FFT!r}, {HMATRIX!r}, got {kind!r}")


def choose_operator(n: int, *, uniform: bool, requested: str = AUTO,
                    dense_limit: int = DENSE_LIMIT) -> str:
    """The operator kind for a grid of ``n`` elements (:func:`resolve_operator`'s kind)."""
    return resolve_operator(n, uniform=uniform, requested=requested,
                            dense_limit=dense_limit).kind


def resolve_operator(n: int, *, uniform: bool, requested: str = AUTO,
                     dense_limit: int = DENSE_LIMIT) -> OperatorChoice:
    """The operator kind for a grid of ``n`` elements, with the reason for it.

    ``"auto"``: dense up to ``dense_limit`` elements (today's path, unchanged), above it the
    block Toeplitz FFT operator on a uniform planar grid, else the H-matrix.  Any other
    ``requested`` kind is returned as is, except ``"fft"`` on a grid that is not uniform.
    The accuracy is left :data:`EXACT`; the H-matrix's is known once it is built.

    Raises
    ------
    ValueError
        An unknown kind, or ``"fft"`` with ``uniform`` false.
    """
    if requested not in OPERATOR_CHOICES:
        raise ValueError(f"expected one of {', '.join(map(repr, OPERATOR_CHOICES))}, got "
                         f"{requested!r}")
    if requested == FFT and not uniform:
        raise ValueError("'fft' needs a uniform planar grid (a block Toeplitz K_s)")
    if requested != AUTO:
        return OperatorChoice(requested, requested, f"requested: operator = {requested!r}")
    if n <= dense_limit:
        return OperatorChoice(DENSE, AUTO, f"auto: n = {n} <= {dense_limit}")
    if uniform:
        return OperatorChoice(FFT, AUTO, f"auto: uniform planar grid, n = {n} > {dense_limit}")
    return OperatorChoice(HMATRIX, AUTO, f"auto: grid not uniform, n = {n} > {dense_limit}")


def memory_estimate(kind: str, nx: int, nz: int, *, refine: int = 1) -> int:
    """Peak bytes to build the fault model's K_s with operator ``kind`` (a priori estimate).

    - dense: :data:`DENSE_MODEL_MATRICES` n x n float64 arrays (the dense fault model);
    - fft: strike rows (nz n), blocks (2 nx nz^2), embedding and spectra (3 L nz^2 with
      L ~ 2 nx) and one cutde row (36 n refine^2);
    - hmatrix: :func:`passivity_cert.model.hmatrix.memory_estimate`.
    """
    n = nx * nz
    if kind == DENSE:
        return DENSE_MODEL_MATRICES * 8 * n * n
    if kind == FFT:
        length = 2 * nx
        return 8 * (n * nz + 2 * nx * nz * nz + 3 * length * nz * nz + 36 * n * refine**2)
    if kind == HMATRIX:
        return hmatrix.memory_estimate(n, refine=refine)
    raise ValueError(f"expected one of {DENSE!r}, {FFT!r}, {HMATRIX!r}, got {kind!r}")


def require_memory(kind: str, nx: int, nz: int, *, refine: int = 1,
                   available: int | None = None) -> None:
    """Refuse, before allocating, an operator that would not fit in memory.

    Parameters
    ----------
    kind : {"dense", "fft", "hmatrix"}
        The chosen kind.
    nx, nz, refine : int
        The grid.
    available : int or None
        Bytes available; ``None`` reads ``/proc/meminfo`` (no check if unreadable).

    Raises
    ------
    ParameterError
        ``fault.operator`` naming the estimate, the memory available and the kinds that fit;
        ``fault.nx`` / ``fault.nz`` (the larger) if no kind fits.
    """
    free = available_memory() if available is None else available
    need = memory_estimate(kind, nx, nz, refine=refine)
    if free is None or need <= free:
        return
    others = {k: memory_estimate(k, nx, nz, refine=refine)
              for k in (DENSE, FFT, HMATRIX) if k != kind}
    fits = [f"operator = {k!r} needs about {format_bytes(v)} and fits" for k, v in others.items()
            if v <= free]
    message = (f"a {nx} x {nz} grid ({nx * nz} elements) with operator {kind!r} needs about "
               f"{format_bytes(need)}, more than the {format_bytes(free)} available "
               f"(MemAvailable); ")
    if fits:
        raise ParameterError("fault.operator", message + "; ".join(fits))
    alternatives = ", ".join(f"{k!r} {format_bytes(v)}" for k, v in others.items())
    raise ParameterError("fault.nx" if nx >= nz else "fault.nz",
                         message + f"no operator fits ({alternatives}); expected a smaller "
                                   f"grid (and nx * nz <= {DENSE_LIMIT} for the dense "
                                   f"parameter set)")
