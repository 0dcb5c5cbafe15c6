"""The along-strike mirror of a uniform planar fault: the dense model of a large fault built from
the two halves of its mirror splitting, without an n x n eigendecomposition (issue #23).

On a uniform grid K_s is block Toeplitz along strike with T_d = T_-d
(:func:`passivity_cert.model.operators.toeplitz_blocks`), so it commutes with the mirror P
(element ``ix + iz nx`` -> ``(nx - 1 - ix) + iz nx``, even nx).  With R the representatives
(``ix < nx / 2``, folded index ``ix + iz nx/2``) and P R their partners, every matrix X that
commutes with P has the blocks

    X[R, R] = X[PR, PR] = X_rr,   X[R, PR] = X[PR, R] = X_rp,

and ``T = [[I, I], [J, -J]] / sqrt 2`` (J: R -> PR) is orthogonal with
``T^T X T = diag(X_rr + X_rp, X_rr - X_rp)``: the symmetric and antisymmetric halves, exactly
decoupled.  For K_s, ``(K_s)_rr[(ix, iz), (jx, jz)] = T_(ix - jx)[iz, jz]`` and
``(K_s)_rp = T_(ix + jx - nx + 1)`` (:func:`mirror_blocks`: the very cutde numbers).

:func:`mirrored_stiffness_matrices` is :func:`passivity_cert.model.fault.stiffness_matrices` for
such a fault, for the plant and the nominal model at once: K^or = G f K_s assembled from the
blocks (no arithmetic but the scaling), the stress-drop factor f from one solve of n/2 (for a
symmetric sigma' the slip K_s^-1 sigma' is symmetric), and H^or = 2 zeta sqrt(m) sqrtm(K^or)
from one eigendecomposition of each n/2 half of K_s (sqrtm(K^or) = T diag(sqrtm(c K_S),
sqrtm(c K_A)) T^T), shared by the nominal model (K0^or = G0 f0 K_s has the same
eigenvectors).  Cost: two dense eigh of n/2 (1/4 of the flops of one of n) and the six
dense n x n matrices the parameter set holds (:data:`MODEL_MATRICES`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["BUILD_MATRICES", "MODEL_MATRICES", "MirroredMatrices", "assemble_mirrored",
           "grid_mirror", "mirror_blocks", "mirror_partner", "mirrored_stiffness_matrices"]

MODEL_MATRICES = 6
"""n x n float64 arrays the parameter set holds: M, K^or, H^or and the nominal M0, K0^or, H0^or."""
BUILD_MATRICES = 2
"""n x n float64 arrays' worth of transient memory in :func:`mirrored_stiffness_matrices`
(the eight n/2 x n/2 halves and eigh's work), on top of :data:`MODEL_MATRICES`."""


def mirror_partner(element_x: ArrayLike | None, element_z: ArrayLike | None) -> NDArray | None:
    """The along-strike mirror of the element centres, as an index array (None: no mirror).

    Element i's partner has centre (x_min + x_max - x_i, z_i), matched to 1e-9 of the fault's
    extent.  None when the centres are unknown, some element has no partner, or an element is
    its own partner (a column on the mirror axis: odd nx).
    """
    if element_x is None or element_z is None:
        return None
    x, z = np.asarray(element_x, dtype=float), np.asarray(element_z, dtype=float)
    if x.ndim != 1 or x.shape != z.shape or x.size < 2:
        return None
    scale = 1e-9 * max(np.ptp(x), np.ptp(z), 1e-300)
    key = {(round(a / scale), round(b / scale)): i for i, (a, b) in enumerate(zip(x, z,
                                                                                 strict=True))}
    centre = x.min() + x.max()
    partner = np.array([key.get((round((centre - a) / scale), round(b / scale)), -1)
                        for a, b in zip(x, z, strict=True)])
    if np.any(partner < 0) or np.any(partner == np.arange(x.size)):
        return None
    if not np.array_equal(partner[partner], np.arange(x.size)):
        return None
    return partner


def grid_mirror(nx: int, nz: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """(representatives R ascending, partner P) of an ``nx`` x ``nz`` grid (even nx)."""
    if nx % 2:
        raise ValueError(f"expected an even nx (no element on the mirror axis), got {nx}")
    idx = np.arange(nx * nz)
    ix, iz = idx % nx, idx // nx
    return np.flatnonzero(ix < nx // 2), (nx - 1 - ix) + iz * nx


def mirror_blocks(blocks: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(K_rr, K_rp)`` (module docstring) from ``blocks[d + nx - 1] = T_d`` (even nx).

    Rows and columns in the order of R ascending: folded index ``ix + iz nx/2``; the entries
    are the blocks' numbers, no arithmetic.
    """
    nx = (blocks.shape[0] + 1) // 2
    nz = blocks.shape[1]
    if nx % 2:
        raise ValueError(f"expected an even nx (no element on the mirror axis), got {nx}")
    half = nx // 2
    rr = np.empty((nz, half, nz, half))
    rp = np.empty((nz, half, nz, half))
    for ix in range(half):
        for jx in range(half):
            rr[:, ix, :, jx] = blocks[ix - jx + nx - 1]      # T_(ix - jx)
            rp[:, ix, :, jx] = blocks[ix + jx]               # T_(ix - (nx - 1 - jx))
    return rr.reshape(nz * half, nz * half), rp.reshape(nz * half, nz * half)


def assemble_mirrored(rr: NDArray[np.float64], rp: NDArray[np.float64], nx: int, *,
                      scale: float = 1.0) -> NDArray[np.float64]:
    """The n x n matrix (element order ``ix + iz nx``) with blocks ``rr``, ``rp`` on R, PR.

    ``scale`` multiplies every entry (one rounding each, as ``scale * X``); the result is
    exactly P-commuting, and exactly symmetric when ``rr`` and ``rp`` are.  It owns its
    entries (filled through a 4-d view), so that a read-only flag on it freezes them.
    """
    half = nx // 2
    nz = rr.shape[0] // half
    matrix = np.empty((nz * nx, nz * nx))
    out = matrix.reshape(nz, nx, nz, nx)
    a = rr.reshape(nz, half, nz, half)
    b = rp.reshape(nz, half, nz, half)
    if scale != 1.0:
        a, b = scale * a, scale * b
    out[:, :half, :, :half] = a                                   # R x R
    out[:, half:, :, half:] = a[:, ::-1, :, ::-1]                 # PR x PR
    out[:, :half, :, half:] = b[:, :, :, ::-1]                    # R x PR
    out[:, half:, :, :half] = b[:, ::-1, :, :]                    # PR x R
    return matrix


@dataclass(frozen=True, eq=False)
class MirroredMatrices:
    """The plant's and the nominal model's M, K^or, H^or (n x n, read-only) and the factors."""

    mass: NDArray[np.float64]
    stiffness: NDArray[np.float64]
    viscosity: NDArray[np.float64]
    nominal_mass: NDArray[np.float64]
    nominal_stiffness: NDArray[np.float64]
    nominal_viscosity: NDArray[np.float64]
    rescale_factor: float


def _identity_times(m: float, n: int) -> NDArray[np.float64]:
    out = np.zeros((n, n))
    out[np.diag_indices(n)] = m
    return out


def _square_root(kernel: NDArray[np.float64]) -> NDArray[np.float64]:
    """sqrtm of a symmetric positive definite half by its eigendecomposition (symmetrised)."""
    eigval, eigvec = np.linalg.eigh(kernel)
    if eigval[0] <= 0:
        raise ValueError(f"stiffness matrix is not positive definite (lambda_min of K_s = "
                         f"{eigval[0]:.3g} 1/m)")
    root = (eigvec * np.sqrt(eigval)) @ eigvec.T
    return 0.5 * (root + root.T)


def mirrored_stiffness_matrices(blocks: NDArray[np.float64], normal_stress: NDArray[np.float64],
                                *, plant: tuple[float, float, float, float],
                                nominal: tuple[float, float, float, float],
                                rescale: bool = True) -> MirroredMatrices:
    """M, K^or, H^or (eq. Fe) of the plant and of the nominal model from the mirror halves.

    Parameters
    ----------
    blocks : ndarray (2 nx - 1, nz, nz)
        The symmetric generating blocks of K_s (1/m), even nx.
    normal_stress : ndarray (n,)
        sigma' (Pa), mirror symmetric (it depends on depth only).
    plant, nominal : (G, rho, L_y, zeta)
        Shear modulus, density, slab length and damping ratio of each model.
    rescale : bool
        Apply the stress-drop factor f = mean(K_s^-1 sigma') / (L_y mean(sigma')).

    Returns
    -------
    MirroredMatrices
        Every n x n matrix exactly symmetric and exactly P-commuting; the plant's factor f.

    Raises
    ------
    ValueError
        K_s not positive definite (an eigenvalue of a half <= 0).
    """
    nx, nz = (blocks.shape[0] + 1) // 2, blocks.shape[1]
    n = nx * nz
    representatives, _ = grid_mirror(nx, nz)
    rr, rp = mirror_blocks(blocks)
    root_sym = _square_root(rr + rp)
    root_anti = _square_root(rr - rp)
    slip_mean = 0.0
    if rescale:
        slip_mean = float(np.mean(np.linalg.solve(rr + rp, normal_stress[representatives])))
    out = {}
    for name, (shear, density, slab, zeta) in (("", plant), ("nominal_", nominal)):
        factor = slip_mean / (slab * float(np.mean(normal_stress))) if rescale else 1.0
        c = shear * factor
        m = density * slab
        stiffness = assemble_mirrored(rr, rp, nx, scale=c)
        coefficient = 2.0 * zeta * np.sqrt(m) * np.sqrt(c)
        viscosity = assemble_mirrored(0.5 * (root_sym + root_anti), 0.5 * (root_sym - root_anti),
                                      nx, scale=coefficient)
        for arr in (stiffness, viscosity):
            arr.setflags(write=False)
        mass = _identity_times(m, n)
        mass.setflags(write=False)
        out.update({f"{name}mass": mass, f"{name}stiffness": stiffness,
                    f"{name}viscosity": viscosity})
        if not name:
            out["rescale_factor"] = factor
    return MirroredMatrices(**out)
