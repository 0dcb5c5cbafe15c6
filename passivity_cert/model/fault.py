"""The paper's fault (Section 6) as a generated model: a vertical strike-slip fault on a grid.

A ``[fault]`` section of a parameter file names a handful of physical quantities (grid, sizes,
rock, stress gradients, wells, nominal-model factors); :func:`expand_fault_section` turns them
into the plant, friction, actuation, observer and geometry sections of a parameter set, in SI
units and per unit fault area (A = 1 per element).

The construction follows the research group's fault model (ERC-INJECT/solve_nivp, MIT, class
``qs_strikeslip_fault`` in ``RL_Adaption/2D_FAULT/plants/faults/strikeslip.py``), see
``docs/fault_model.md`` for every number and its source:

- K_s: elastic interaction matrix (:mod:`passivity_cert.model.kernel`, or a stored file), rescaled
by
  the factor that makes the average slip under a stress drop proportional to sigma' equal to
  that of a single patch of width L_y: mean(K_s^-1 sigma') / (L_y mean(sigma'));
- K^or = G K_s, M = rho L_y I, H^or = 2 zeta sqrtm(M K^or)  (eq. Fe);
- sigma' = sigma_n - p_w, sigma_n = gamma_s z, p_w = max(gamma_w z, sigma_n - cap);
- C_p: one well per block of a ``wells_x`` x ``wells_z`` partition of the grid (eq. Coulomb);
- C_m = (1/n) 1^T: the averaged slip rate (Section 6);
- nominal (observer) model: the same construction with G0, rho0, L_y0, zeta0 scaled by factors.
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from passivity_cert.model import kernel as _kernel
from passivity_cert.model import mirror as _mirror
from passivity_cert.model import operators as _operators
from passivity_cert.model.errors import FLOAT_RANGE, ParameterError, huge_integer
from passivity_cert.model.operator_base import format_bytes, require_memory_bytes

__all__ = [
    "FaultModel",
    "FaultSpec",
    "critical_slip_distance",
    "effective_normal_stress",
    "expand_fault_section",
    "generate_fault",
    "mirror_memory_estimate",
    "relation_matrix_blocks",
    "stiffness_matrices",
    "stress_drop_factor",
    "unstable_mode_count",
]

CUTDE = "cutde"
MAX_ELEMENTS = _operators.DENSE_LIMIT
"""Largest grid the generator accepts: the model's matrices are dense n x n."""
MAX_REFINE = 8
MAX_GRID_ELEMENTS = 10_000_000
"""Largest nx * nz any build accepts, checked before the memory estimates: the mirror build's
n x n matrices alone would need 6 PB (the machine's memory refuses far smaller grids)."""
MAX_ASPECT_RATIO = 1000.0
"""Most elongated element the cutde kernel accepts (its self-stiffness is within 0.1 % of the
closed form at 1000:1 and degrades beyond)."""


@dataclass(frozen=True)
class FaultSpec:
    """The ``[fault]`` generator keys (SI units); defaults are the paper's fault.

    Attributes
    ----------
    nx, nz : int
        Elements along strike and down dip.
    length, depth : float
        Fault length along strike and down-dip extent (m).
    out_of_plane_length : float or None
        L_y (m), the width of the slab in the mass M = rho L_y I and in the rescaling of K_s;
        ``None`` means ``length`` (the group's choice L_y = L_x).
    shear_modulus, density, poisson : float
        G (Pa), rho (kg/m^3), Poisson's ratio of the half-space.
    normal_stress_gradient, hydrostatic_gradient : float
        gamma_s, gamma_w (Pa/m): sigma_n = gamma_s z, p_w = max(gamma_w z, sigma_n - cap).
    stress_cap : float
        Maximum effective normal stress sigma_n - p_w (Pa).
    damping_ratio : float
        zeta in H^or = 2 zeta sqrtm(M K^or).
    wells_x, wells_z : int
        The grid is partitioned into wells_x x wells_z blocks, one well per block.
    nominal_shear_modulus, nominal_density, nominal_length, nominal_damping : float
        Factors giving the observer's nominal G0, rho0, L_y0, zeta0.
    kernel : str
        ``"cutde"`` (computed) or a ``.npy`` file: a path (relative to the working directory)
        or the name of a file shipped in ``passivity_cert/data``.
    kernel_scale : float
        Factor turning a stored file into K_s in 1/m with positive diagonal (the group's files:
        1/km with the opposite sign, so -1e-3).
    kernel_refine : int
        Sub-rectangles per element side for the cutde kernel.
    rescale : bool
        Apply the group's stress-drop rescaling of K_s.
    operator : str
        How K_s is built: ``"auto"`` (dense up to MAX_ELEMENTS, block Toeplitz FFT above),
        ``"dense"``, ``"fft"`` or ``"hmatrix"`` (:mod:`passivity_cert.model.operators`); the
        resolved kind is :attr:`operator_kind`.  The parameter set's matrices stay dense.
    """

    nx: int = 10
    nz: int = 10
    length: float = 3000.0
    depth: float = 3000.0
    out_of_plane_length: float | None = None
    shear_modulus: float = 30e9
    density: float = 2500.0
    poisson: float = 0.25
    normal_stress_gradient: float = 25e3
    hydrostatic_gradient: float = 10e3
    stress_cap: float = 100e6
    damping_ratio: float = 0.8 / 3.0
    wells_x: int = 2
    wells_z: int = 2
    nominal_shear_modulus: float = 1.1
    nominal_density: float = 1.1
    nominal_length: float = 1.1
    nominal_damping: float = 0.8
    kernel: str = CUTDE
    kernel_scale: float = -1e-3
    kernel_refine: int = 1
    rescale: bool = True
    operator: str = _operators.AUTO

    @property
    def operator_choice(self) -> _operators.OperatorChoice:
        """The resolved operator and why (its accuracy: :attr:`FaultModel.operator`)."""
        if self.kernel != CUTDE:
            return _operators.OperatorChoice(_operators.DENSE, self.operator,
                                             f"stored kernel file {self.kernel}")
        return _operators.resolve_operator(self.n, uniform=True, requested=self.operator)

    @property
    def operator_kind(self) -> str:
        """The resolved operator: ``"dense"``, ``"fft"`` or ``"hmatrix"``."""
        return self.operator_choice.kind

    @property
    def n(self) -> int:
        """Number of elements."""
        return self.nx * self.nz

    @property
    def mirror_build(self) -> bool:
        """Whether the model is built from its mirror halves (:mod:`passivity_cert.model.
        mirror`): above ``MAX_ELEMENTS`` elements, with the FFT operator, the cutde kernel
        and an even nx."""
        return (self.n > MAX_ELEMENTS and self.kernel == CUTDE and self.nx % 2 == 0
                and self.operator_kind == _operators.FFT)

    @property
    def slab_length(self) -> float:
        """L_y (m)."""
        return self.length if self.out_of_plane_length is None else self.out_of_plane_length

    @classmethod
    def from_mapping(cls, section: Mapping[str, Any], *, dense: bool = True) -> FaultSpec:
        """Validate a ``[fault]`` table; errors name the key as ``fault.<key>``.

        ``dense=False`` (the mirror-folded plant, :mod:`passivity_cert.model.folded`, which
        checks its own memory estimate) skips the dense limit ``MAX_ELEMENTS`` and the
        operator's memory guard.
        """
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(section) - known)
        if unknown:
            raise ParameterError(f"fault.{unknown[0]}",
                                 f"unknown key; expected one of {', '.join(sorted(known))}")
        values: dict[str, Any] = {}
        for key, value in section.items():
            values[key] = _CHECKS[key](f"fault.{key}", value)
        spec = cls(**values)
        if spec.n > MAX_GRID_ELEMENTS:
            raise ParameterError("fault.nx" if spec.nx >= spec.nz else "fault.nz",
                                 f"expected nx * nz <= {MAX_ELEMENTS} (the dense build), and "
                                 f"never more than {MAX_GRID_ELEMENTS:,} elements (the mirror "
                                 f"build's n x n matrices would not fit in any memory), got "
                                 f"nx = {_count(spec.nx)}, nz = {_count(spec.nz)}")
        if spec.kernel_refine > MAX_REFINE:
            raise ParameterError("fault.kernel_refine",
                                 f"expected at most {MAX_REFINE}, got {_count(spec.kernel_refine)}")
        if spec.kernel != CUTDE and spec.operator not in (_operators.AUTO, _operators.DENSE):
            raise ParameterError("fault.operator", f"expected \"auto\" or \"dense\" with a "
                                                   f"stored kernel file (\"{spec.operator}\" "
                                                   f"builds the kernel with cutde: set "
                                                   f"fault.kernel = \"cutde\")")
        if dense:
            _operators.require_memory(spec.operator_kind, spec.nx, spec.nz,
                                      refine=spec.kernel_refine)
        if dense and spec.mirror_build:
            _require_mirror_memory(spec)
        elif dense and spec.n > MAX_ELEMENTS:
            raise ParameterError("fault.nx" if spec.nx >= spec.nz else "fault.nz",
                                 f"expected nx * nz <= {MAX_ELEMENTS} for the dense build (the "
                                 f"matrices from an n x n eigendecomposition), or operator "
                                 f"\"fft\" (\"auto\" above {MAX_ELEMENTS}) with the cutde "
                                 f"kernel and an even nx for the mirror build "
                                 f"(passivity_cert.model.mirror), got {spec.nx} x {spec.nz} "
                                 f"with operator {spec.operator_kind!r}")
        for axis in ("x", "z"):
            wells, cells = getattr(spec, f"wells_{axis}"), getattr(spec, f"n{axis}")
            if wells > cells:
                raise ParameterError(f"fault.wells_{axis}",
                                     f"expected at most n{axis} = {cells} wells, got "
                                     f"{_count(wells)}")
        dx, dz = spec.length / spec.nx, spec.depth / spec.nz
        if spec.kernel == CUTDE and max(dx / dz, dz / dx) > MAX_ASPECT_RATIO:
            raise ParameterError("fault.length" if dx > dz else "fault.depth",
                                 f"expected elements no more elongated than "
                                 f"{MAX_ASPECT_RATIO:g}:1 for the cutde kernel, got "
                                 f"{dx:.3g} m x {dz:.3g} m (length/nx x depth/nz)")
        if spec.hydrostatic_gradient >= spec.normal_stress_gradient:
            raise ParameterError("fault.hydrostatic_gradient",
                                 "expected less than normal_stress_gradient (positive effective "
                                 "normal stress)")
        return spec


def mirror_memory_estimate(nx: int, nz: int, *, refine: int = 1) -> int:
    """Peak bytes of the mirror build of an ``nx`` x ``nz`` parameter set: the FFT operator's
    build and ``MODEL_MATRICES + BUILD_MATRICES`` n x n float64 arrays (6.4 GB at n = 10,000;
    the certificate's checks need about as much again, ``docs/operators.md``)."""
    n = nx * nz
    return (_operators.memory_estimate(_operators.FFT, nx, nz, refine=refine)
            + 8 * (_mirror.MODEL_MATRICES + _mirror.BUILD_MATRICES) * n * n)


def _require_mirror_memory(spec: FaultSpec) -> None:
    need = mirror_memory_estimate(spec.nx, spec.nz, refine=spec.kernel_refine)
    require_memory_bytes(
        need, f"the mirror build of a {spec.nx} x {spec.nz} parameter set ({spec.n} elements: "
              f"{_mirror.MODEL_MATRICES} dense n x n matrices of "
              f"{format_bytes(8 * spec.n**2)} and the build's work)", "fault.nx")


def _count(value: int) -> str:
    """An integer as an error message writes it: in full, or its magnitude when it has more
    than 15 digits (a 400-digit count is not repeated)."""
    if value < 10**15:
        return str(value)
    if huge_integer(value):
        return f"an integer of about {int(value.bit_length() * 0.30103) + 1} digits"
    return f"about {float(value):.3g}"


def _positive_int(key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ParameterError(key, f"expected a positive integer, got {value!r}")
    return int(value)


def _number(key: str, value: Any) -> float:
    if huge_integer(value):
        raise ParameterError(key, f"expected a finite number, got an integer beyond the float "
                                  f"range ({FLOAT_RANGE})")
    if (isinstance(value, bool) or not isinstance(value, numbers.Real)
            or not np.isfinite(value)):
        raise ParameterError(key, f"expected a finite number, got {value!r}")
    return float(value)


def _positive(key: str, value: Any) -> float:
    out = _number(key, value)
    if not out > 0:
        raise ParameterError(key, f"expected a positive number, got {out:g}")
    return out


def _non_negative(key: str, value: Any) -> float:
    out = _number(key, value)
    if out < 0:
        raise ParameterError(key, f"expected a non-negative number, got {out:g}")
    return out


def _poisson(key: str, value: Any) -> float:
    out = _number(key, value)
    if not -1.0 < out < 0.5:
        raise ParameterError(key, f"expected a Poisson's ratio in (-1, 0.5), got {out:g}")
    return out


def _nonzero(key: str, value: Any) -> float:
    out = _number(key, value)
    if out == 0:
        raise ParameterError(key, "expected a non-zero factor")
    return out


def _boolean(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ParameterError(key, f"expected true or false, got {value!r}")
    return value


def _operator_name(key: str, value: Any) -> str:
    if value not in _operators.OPERATOR_CHOICES:
        raise ParameterError(key, f"expected one of "
                                  f"{', '.join(map(repr, _operators.OPERATOR_CHOICES))}, got "
                                  f"{value!r}")
    return value


def _kernel_name(key: str, value: Any) -> str:
    if not isinstance(value, str) or not value:
        raise ParameterError(key, f"expected \"{CUTDE}\" or a .npy file name, got {value!r}")
    return value


_CHECKS = {
    "nx": _positive_int, "nz": _positive_int, "wells_x": _positive_int,
    "wells_z": _positive_int, "kernel_refine": _positive_int,
    "length": _positive, "depth": _positive, "out_of_plane_length": _positive,
    "shear_modulus": _positive, "density": _positive, "poisson": _poisson,
    "normal_stress_gradient": _positive, "hydrostatic_gradient": _non_negative,
    "stress_cap": _positive, "damping_ratio": _non_negative,
    "nominal_shear_modulus": _positive, "nominal_density": _positive,
    "nominal_length": _positive, "nominal_damping": _non_negative,
    "kernel": _kernel_name, "kernel_scale": _nonzero, "rescale": _boolean,
    "operator": _operator_name,
}


@dataclass(frozen=True, eq=False)
class FaultModel:
    """A generated fault: matrices in SI, per unit area (see the module docstring).

    ``kernel`` is K_s (n x n, 1/m), or for the mirror build (``spec.mirror_build``) its
    generating blocks (2 nx - 1, nz, nz) (:mod:`passivity_cert.model.mirror`).
    """

    spec: FaultSpec
    element_x: NDArray[np.float64]
    element_z: NDArray[np.float64]
    kernel: NDArray[np.float64]
    rescale_factor: float
    mass: NDArray[np.float64]
    stiffness: NDArray[np.float64]
    viscosity: NDArray[np.float64]
    normal_stress: NDArray[np.float64]
    relation_matrix: NDArray[np.float64]
    output: NDArray[np.float64]
    nominal_mass: NDArray[np.float64]
    nominal_stiffness: NDArray[np.float64]
    nominal_viscosity: NDArray[np.float64]
    operator: _operators.OperatorChoice
    """The operator K_s was built with, the reason and the built operator's accuracy."""

    def sections(self) -> dict[str, dict[str, Any]]:
        """The parameter-file sections this fault generates."""
        return {
            "plant": {"mass": self.mass, "stiffness": self.stiffness,
                      "viscosity": self.viscosity},
            "friction": {"area": np.ones(self.spec.n), "normal_stress": self.normal_stress},
            "actuation": {"relation_matrix": self.relation_matrix},
            "observer": {"output": self.output, "nominal_mass": self.nominal_mass,
                         "nominal_stiffness": self.nominal_stiffness,
                         "nominal_viscosity": self.nominal_viscosity},
            "geometry": {"element_x": self.element_x, "element_z": self.element_z},
        }


def effective_normal_stress(depth: NDArray[np.float64], normal_stress_gradient: float,
                            hydrostatic_gradient: float, stress_cap: float
                            ) -> NDArray[np.float64]:
    """sigma' = sigma_n - p_w with sigma_n = gamma_s z, p_w = max(gamma_w z, sigma_n - cap) (Pa)."""
    sigma_n = normal_stress_gradient * np.asarray(depth, dtype=float)
    p_w = np.maximum(hydrostatic_gradient * np.asarray(depth, dtype=float), sigma_n - stress_cap)
    return sigma_n - p_w


def stress_drop_factor(kernel: NDArray[np.float64], normal_stress: NDArray[np.float64],
                       slab_length: float) -> float:
    """The group's rescaling factor of K_s (dimensionless).

    Chosen so that the average slip under a stress drop ``c sigma'`` equals ``c sigma' L_y / G``
    averaged, i.e. ``mean(K_s^-1 sigma') / (L_y mean(sigma'))``; the drop fraction c and G
    cancel.  About 0.523 for the paper's 10 x 10 fault with the group's kernel.
    """
    slip = np.linalg.solve(kernel, normal_stress)
    return float(np.mean(slip) / (slab_length * np.mean(normal_stress)))


def stiffness_matrices(kernel: NDArray[np.float64], normal_stress: NDArray[np.float64], *,
                       shear_modulus: float, density: float, slab_length: float,
                       damping_ratio: float, rescale: bool = True
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                  NDArray[np.float64], float]:
    """M, K^or, H^or (eq. Fe) of the fault and the rescaling factor used.

    M = rho L_y I, K^or = G f K_s, H^or = 2 zeta sqrtm(M K^or), with f from
    :func:`stress_drop_factor` (1 if ``rescale`` is false).  M is a multiple of I, so
    sqrtm(M K^or) = sqrt(rho L_y) sqrtm(K^or), formed from the symmetric eigendecomposition of
    K^or (exactly symmetric, no complex round-off as with ``scipy.linalg.sqrtm``).
    """
    n = kernel.shape[0]
    factor = stress_drop_factor(kernel, normal_stress, slab_length) if rescale else 1.0
    with np.errstate(over="ignore", invalid="ignore"):
        stiffness = shear_modulus * factor * 0.5 * (kernel + kernel.T)
    if not np.all(np.isfinite(stiffness)):
        raise MatrixOverflow("stiffness")
    m = density * slab_length
    mass = m * np.eye(n)
    eigval, eigvec = np.linalg.eigh(stiffness)
    if eigval[0] <= 0:
        raise ValueError(f"stiffness matrix is not positive definite (lambda_min = "
                         f"{eigval[0]:.3g} Pa/m)")
    with np.errstate(over="ignore", invalid="ignore"):
        viscosity = 2.0 * damping_ratio * np.sqrt(m) * (eigvec * np.sqrt(eigval)) @ eigvec.T
        viscosity = 0.5 * (viscosity + viscosity.T)
    if not np.all(np.isfinite(viscosity)):
        raise MatrixOverflow("viscosity")
    return mass, stiffness, viscosity, factor


class MatrixOverflow(ValueError):
    """A matrix of :func:`stiffness_matrices` overflows (``matrix``: ``"stiffness"`` or
    ``"viscosity"``): the rock's values are too large for float64."""

    def __init__(self, matrix: str) -> None:
        super().__init__(f"the {matrix} matrix overflows to inf or NaN")
        self.matrix = matrix


def relation_matrix_blocks(nx: int, nz: int, wells_x: int, wells_z: int) -> NDArray[np.float64]:
    """C_p (n x q, q = wells_x wells_z): well ``bx + bz wells_x`` acts on block (bx, bz).

    The blocks split the grid as evenly as possible (``floor(i wells_x / nx)``), so every row
    has exactly one 1 and every well at least one element (full rank, Assumption A6).
    """
    idx = np.arange(nx * nz)
    bx = (idx % nx) * wells_x // nx
    bz = (idx // nx) * wells_z // nz
    cp = np.zeros((nx * nz, wells_x * wells_z))
    cp[idx, bx + bz * wells_x] = 1.0
    return cp


def _load_kernel(spec: FaultSpec) -> tuple[NDArray[np.float64], _operators.Accuracy]:
    """K_s (1/m) and the accuracy of the operator that built it."""
    if spec.kernel == CUTDE and spec.operator_kind != _operators.DENSE:
        built = _operators.fault_kernel_operator(
            spec.operator_kind, spec.nx, spec.nz, spec.length, spec.depth,
            poisson=spec.poisson, refine=spec.kernel_refine)
        kernel = built.to_dense()
        kernel.setflags(write=False)
        return kernel, built.accuracy
    if spec.kernel == CUTDE:
        try:
            return _kernel.interaction_matrix(spec.nx, spec.nz, spec.length, spec.depth,
                                              poisson=spec.poisson,
                                              refine=spec.kernel_refine), _operators.EXACT
        except RuntimeError as exc:
            raise ParameterError("fault.kernel", f"the cutde kernel of this grid is unusable: "
                                                 f"{exc}") from None
    path = Path(spec.kernel)
    if not path.is_file():
        shipped = resources.files("passivity_cert.data").joinpath(spec.kernel)
        if not shipped.is_file():
            raise ParameterError("fault.kernel", f"expected \"{CUTDE}\" or an existing .npy "
                                                 f"file; {spec.kernel!r} not found")
        path = Path(str(shipped))
    try:
        return _kernel.load_kernel(path, spec.n, scale=spec.kernel_scale), _operators.EXACT
    except ValueError as exc:
        raise ParameterError("fault.kernel", str(exc)) from None


def generate_fault(spec: FaultSpec) -> FaultModel:
    """Build the fault model of ``spec`` (plant, nominal model, wells, sensor, geometry)."""
    x, z = _kernel.element_centres(spec.nx, spec.nz, spec.length, spec.depth)
    sigma = effective_normal_stress(z, spec.normal_stress_gradient, spec.hydrostatic_gradient,
                                    spec.stress_cap)
    if not np.all(sigma > 0):
        raise ParameterError("fault.stress_cap", f"expected a cap that leaves a positive "
                                                 f"effective normal stress sigma' at every "
                                                 f"element, got min sigma' = {sigma.min():g} Pa")
    for nominal in (False, True):
        _require_finite_rock(spec, nominal)
    if spec.mirror_build:
        return _mirror_fault(spec, x, z, sigma)
    ks, accuracy = _load_kernel(spec)
    built = []
    for nominal in (False, True):
        G, rho, length, zeta = _rock(spec, nominal)
        try:
            built.append(stiffness_matrices(ks, sigma, shear_modulus=G, density=rho,
                                            slab_length=length, damping_ratio=zeta,
                                            rescale=spec.rescale))
        except MatrixOverflow as exc:
            keys = _rock_keys(spec, nominal)
            key = keys[0] if exc.matrix == "stiffness" else keys[3]
            raise _overflow(key, nominal, _WHAT[exc.matrix]) from None
        except ValueError as exc:
            raise ParameterError("fault.kernel", str(exc)) from None
    (mass, stiffness, viscosity, factor), (nominal_mass, nominal_stiffness,
                                           nominal_viscosity, _) = built
    n = spec.n
    return FaultModel(
        spec=spec, element_x=x, element_z=z, kernel=ks, rescale_factor=factor,
        mass=mass, stiffness=stiffness, viscosity=viscosity, normal_stress=sigma,
        relation_matrix=relation_matrix_blocks(spec.nx, spec.nz, spec.wells_x, spec.wells_z),
        output=np.full((1, n), 1.0 / n),
        nominal_mass=nominal_mass, nominal_stiffness=nominal_stiffness,
        nominal_viscosity=nominal_viscosity,
        operator=replace(spec.operator_choice, accuracy=accuracy),
    )


def _rock(spec: FaultSpec, nominal: bool) -> tuple[float, float, float, float]:
    """(G, rho, L_y, zeta) of the plant, or of the nominal model (the factors times them)."""
    if not nominal:
        return spec.shear_modulus, spec.density, spec.slab_length, spec.damping_ratio
    with np.errstate(over="ignore"):
        return (float(np.float64(spec.nominal_shear_modulus) * spec.shear_modulus),
                float(np.float64(spec.nominal_density) * spec.density),
                float(np.float64(spec.nominal_length) * spec.slab_length),
                float(np.float64(spec.nominal_damping) * spec.damping_ratio))


def _rock_keys(spec: FaultSpec, nominal: bool) -> tuple[str, str, str, str]:
    """The ``[fault]`` keys of (G, rho, L_y, zeta) of :func:`_rock`."""
    if nominal:
        return ("nominal_shear_modulus", "nominal_density", "nominal_length",
                "nominal_damping")
    length = "length" if spec.out_of_plane_length is None else "out_of_plane_length"
    return "shear_modulus", "density", length, "damping_ratio"


_WHAT = {"stiffness": "stiffness K^or = G f K_s",
         "viscosity": "viscosity H^or = 2 zeta sqrtm(M K^or)"}


def _overflow(key: str, nominal: bool, what: str) -> ParameterError:
    model = "the nominal model's" if nominal else "the plant's"
    return ParameterError(f"fault.{key}", f"expected a value for which {model} {what} is "
                                          f"finite, got one that overflows it to inf or NaN "
                                          f"(an absurd magnitude?)")


def _require_finite_rock(spec: FaultSpec, nominal: bool) -> None:
    """Refuse a factor whose product with the plant's value (the nominal model) overflows,
    and a mass rho L_y that does."""
    G, rho, length, zeta = _rock(spec, nominal)
    keys = _rock_keys(spec, nominal)
    names = (("G", "rho", "L_y", "zeta") if not nominal else
             tuple(f"{what} = {key} x {base}" for what, key, base in zip(
                 ("G", "rho", "L_y", "zeta"), keys, _rock_keys(spec, False), strict=True)))
    for key, name, value in zip(keys, names, (G, rho, length, zeta), strict=True):
        if not np.isfinite(value):
            raise _overflow(key, nominal, name)
    with np.errstate(over="ignore"):
        mass = np.float64(rho) * length
    if not np.isfinite(mass):
        key = keys[1] if rho / _rock(FaultSpec(), nominal)[1] >= length / 3000.0 else keys[2]
        raise _overflow(key, nominal, "mass M = rho L_y I")


def _read_only(arr: NDArray[np.float64]) -> NDArray[np.float64]:
    arr.setflags(write=False)
    return arr


def _mirror_fault(spec: FaultSpec, x: NDArray[np.float64], z: NDArray[np.float64],
                  sigma: NDArray[np.float64]) -> FaultModel:
    """:func:`generate_fault` above ``MAX_ELEMENTS``: the matrices from the mirror halves of
    the FFT operator's blocks (:func:`passivity_cert.model.mirror.mirrored_stiffness_matrices`;
    ``FaultModel.kernel`` holds the blocks, not an n x n K_s)."""
    blocks = _operators.toeplitz_blocks(spec.nx, spec.nz, spec.length, spec.depth,
                                        poisson=spec.poisson, refine=spec.kernel_refine)
    try:
        built = _mirror.mirrored_stiffness_matrices(
            blocks, sigma, rescale=spec.rescale,
            plant=(spec.shear_modulus, spec.density, spec.slab_length, spec.damping_ratio),
            nominal=(spec.nominal_shear_modulus * spec.shear_modulus,
                     spec.nominal_density * spec.density,
                     spec.nominal_length * spec.slab_length,
                     spec.nominal_damping * spec.damping_ratio))
    except ValueError as exc:
        raise ParameterError("fault.kernel", str(exc)) from None
    n = spec.n
    choice = spec.operator_choice
    return FaultModel(
        spec=spec, element_x=x, element_z=z, kernel=_read_only(blocks),
        rescale_factor=built.rescale_factor, mass=built.mass, stiffness=built.stiffness,
        viscosity=built.viscosity, normal_stress=sigma,
        relation_matrix=relation_matrix_blocks(spec.nx, spec.nz, spec.wells_x, spec.wells_z),
        output=np.full((1, n), 1.0 / n), nominal_mass=built.nominal_mass,
        nominal_stiffness=built.nominal_stiffness, nominal_viscosity=built.nominal_viscosity,
        operator=replace(choice, reason=f"{choice.reason}; matrices from the mirror halves"),
    )


def expand_fault_section(section: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Expand a ``[fault]`` generator table into parameter-file sections.

    Parameters
    ----------
    section : Mapping
        The ``[fault]`` keys (see :class:`FaultSpec`).

    Returns
    -------
    dict
        ``plant{mass, stiffness, viscosity}``, ``friction{area, normal_stress}``,
        ``actuation{relation_matrix}``, ``observer{output, nominal_mass, nominal_stiffness,
        nominal_viscosity}``, ``geometry{element_x, element_z}``; numpy arrays in SI.

    Raises
    ------
    ParameterError
        ``fault.<key>`` with what was expected.
    """
    return generate_fault(FaultSpec.from_mapping(section)).sections()


def unstable_mode_count(stiffness: NDArray[np.float64], normal_stress: NDArray[np.float64],
                        weakening_rate: float | NDArray[np.float64]) -> int:
    """Number of negative eigenvalues of K^or - diag(sigma' |d mu / d delta|) (unstable modes).

    Evaluated at delta = 0; ``weakening_rate`` is |dmu| / d_c for the exponential law (1/m).
    """
    stiffness_eff = stiffness - np.diag(np.asarray(normal_stress) * weakening_rate)
    return int(np.sum(np.linalg.eigvalsh(0.5 * (stiffness_eff + stiffness_eff.T)) < 0))


def critical_slip_distance(stiffness: NDArray[np.float64], normal_stress: NDArray[np.float64],
                           dmu: float) -> float:
    """d_c above which K^or - diag(sigma' |dmu| / d_c) is positive definite (m).

    The smallest generalized eigenvalue s of K^or v = s diag(sigma' |dmu|) v gives d_c* = 1/s.
    """
    if dmu == 0:
        raise ValueError("dmu = 0: the law does not weaken, there is no critical slip distance")
    weights = np.asarray(normal_stress, dtype=float) * abs(dmu)
    s = scipy.linalg.eigh(0.5 * (stiffness + stiffness.T), np.diag(weights), eigvals_only=True,
                          subset_by_index=[0, 0])[0]
    return float(1.0 / s)
