"""The mirror-folded plant of a uniform planar fault: M, K^or, H^or on half the elements.

On a uniform grid K_s is block Toeplitz along strike with T_d = T_-d
(:func:`passivity_cert.model.operators.toeplitz_blocks`), so it commutes with the along-strike
mirror P (element ``ix + iz nx`` -> ``(nx - 1 - ix) + iz nx``), and so do K^or = G f K_s and
H^or = 2 zeta sqrtm(M K^or) with M = m I (eq. Fe).  On mirror-symmetric vectors (u = P u) they
act through the *folded* matrices on the representatives R = {ix < nx / 2} (even nx):

    K_R[(ix, iz), (jx, jz)] = T_(ix - jx)[iz, jz] + T_(ix + jx - nx + 1)[iz, jz],

built here from the 2 nx - 1 generating blocks without forming any n x n array: (n/2)^2
entries, 1/4 of the dense matrix.  Every function of K^or restricted to the symmetric subspace
is the same function of K_R, so H_R = 2 zeta sqrt(m) K_R^(1/2) comes from one dense eigh of
n/2 (the symmetric block of the mirror splitting; the antisymmetric block is not needed for a
symmetric state), and the stress-drop factor f from one solve of n/2: for a symmetric sigma'
the slip K_s^-1 sigma' is symmetric and its mean is that over R.

This is the plant of ``sim.mirror`` for faults larger than the dense parameter set allows
(``MAX_ELEMENTS``): a mirror-symmetric uncontrolled run (the earthquake).  It is not a
parameter set: no nominal model, wells, sensor or gains, no certificate.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from passivity_cert.model import operators as _operators
from passivity_cert.model.errors import ParameterError
from passivity_cert.model.fault import CUTDE, FaultSpec, effective_normal_stress
from passivity_cert.model.kernel import element_centres
from passivity_cert.model.mirror import mirror_blocks
from passivity_cert.model.operator_base import format_bytes, require_memory_bytes

__all__ = ["FOLDED_MATRICES", "FoldedFault", "fold_blocks", "folded_fault", "memory_estimate"]

FOLDED_MATRICES = 10
"""(n/2) x (n/2) float64 arrays at the peak of building the folded plant and running it
(K_s,R, its LU, K_R, eigh's input, vectors and workspace, H_R; then the simulator's M, K, H
and the layout's reordered K, H): the memory estimate of :func:`memory_estimate`."""


@dataclass(frozen=True)
class FoldedFault:
    """The folded plant (module docstring).

    Attributes
    ----------
    spec : the ``[fault]`` keys
    element_x, element_z : (n,) centres of every element (m)
    representatives : (n/2,) element indices of R, ascending (``ix + iz nx``, ix < nx / 2)
    partner : (n,) the mirror permutation P
    mass : m = rho L_y (M = m I, kg/m^2)
    stiffness, viscosity : (n/2, n/2) K_R, H_R (Pa/m, Pa s/m), symmetric
    normal_stress : (n/2,) sigma' on R (Pa)
    rescale_factor : the stress-drop factor f of K^or = G f K_s
    memory_bytes : the estimate checked before building (``memory_estimate``)
    """

    spec: FaultSpec
    element_x: NDArray[np.float64]
    element_z: NDArray[np.float64]
    representatives: NDArray[np.int64]
    partner: NDArray[np.int64]
    mass: float
    stiffness: NDArray[np.float64]
    viscosity: NDArray[np.float64]
    normal_stress: NDArray[np.float64]
    rescale_factor: float
    memory_bytes: int

    @property
    def n(self) -> int:
        """Elements of the full fault."""
        return self.partner.size


def memory_estimate(nx: int, nz: int, *, refine: int = 1) -> int:
    """Peak bytes of building and running the folded plant: the FFT operator's build
    (:func:`passivity_cert.model.operators.memory_estimate`) plus ``FOLDED_MATRICES``
    (n/2)^2 float64 arrays."""
    half = nx * nz // 2
    return (_operators.memory_estimate(_operators.FFT, nx, nz, refine=refine)
            + 8 * FOLDED_MATRICES * half * half)


def fold_blocks(blocks: NDArray[np.float64]) -> NDArray[np.float64]:
    """K_R (module docstring) from the generating blocks ``blocks[d + nx - 1] = T_d`` (even nx).

    Rows and columns in the order of R ascending: folded index ``ix + iz nx/2``; K_R is the
    symmetric half ``K_rr + K_rp`` of :func:`passivity_cert.model.mirror.mirror_blocks`.
    """
    rr, rp = mirror_blocks(blocks)
    folded = rr + rp
    return 0.5 * (folded + folded.T)


def folded_fault(section: Mapping[str, Any]) -> FoldedFault:
    """Build the folded plant of a ``[fault]`` table (any size that fits in memory).

    The table is validated as for the parameter set (``FaultSpec.from_mapping``) except for
    the dense limit ``MAX_ELEMENTS``; the kernel must be ``"cutde"`` (a uniform grid) and nx
    even.  Before anything is allocated, :func:`memory_estimate` is compared with the memory
    available (``ParameterError`` naming ``fault.nx``, exit 2 in a CLI).
    """
    spec = FaultSpec.from_mapping(section, dense=False)
    if spec.kernel != CUTDE:
        raise ParameterError("fault.kernel", f"expected \"{CUTDE}\" for the folded plant (a "
                                             f"uniform grid), got {spec.kernel!r}")
    if spec.nx % 2:
        raise ParameterError("fault.nx", f"expected an even nx for the folded plant (no "
                                         f"element on the mirror axis), got {spec.nx}")
    need = memory_estimate(spec.nx, spec.nz, refine=spec.kernel_refine)
    require_memory_bytes(need, f"the folded plant of a {spec.nx} x {spec.nz} grid "
                               f"({spec.n} elements, {FOLDED_MATRICES} arrays of "
                               f"{format_bytes(8 * (spec.n // 2) ** 2)})", "fault.nx")
    x, z = element_centres(spec.nx, spec.nz, spec.length, spec.depth)
    ix, iz = np.arange(spec.n) % spec.nx, np.arange(spec.n) // spec.nx
    partner = (spec.nx - 1 - ix) + iz * spec.nx
    rep = np.flatnonzero(ix < spec.nx // 2)
    sigma = effective_normal_stress(z[rep], spec.normal_stress_gradient,
                                    spec.hydrostatic_gradient, spec.stress_cap)
    if not np.all(sigma > 0):
        raise ParameterError("fault.stress_cap", f"expected a cap that leaves a positive "
                                                 f"effective normal stress sigma' at every "
                                                 f"element, got min sigma' = {sigma.min():g} Pa")
    kernel = fold_blocks(_operators.toeplitz_blocks(spec.nx, spec.nz, spec.length, spec.depth,
                                                    poisson=spec.poisson,
                                                    refine=spec.kernel_refine))
    factor = 1.0
    if spec.rescale:
        factor = float(np.mean(np.linalg.solve(kernel, sigma))
                       / (spec.slab_length * np.mean(sigma)))
    kernel *= spec.shear_modulus * factor
    m = spec.density * spec.slab_length
    eigval, eigvec = np.linalg.eigh(kernel)
    if eigval[0] <= 0:
        raise ParameterError("fault.kernel", f"the folded stiffness is not positive definite "
                                             f"(lambda_min = {eigval[0]:.3g} Pa/m)")
    viscosity = 2.0 * spec.damping_ratio * np.sqrt(m) * (eigvec * np.sqrt(eigval)) @ eigvec.T
    del eigvec
    viscosity = 0.5 * (viscosity + viscosity.T)
    for arr in (kernel, viscosity, sigma):
        arr.setflags(write=False)
    return FoldedFault(spec=spec, element_x=x, element_z=z, representatives=rep,
                       partner=partner, mass=m, stiffness=kernel, viscosity=viscosity,
                       normal_stress=sigma, rescale_factor=factor, memory_bytes=need)
