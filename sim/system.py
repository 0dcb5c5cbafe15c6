"""The plant: an n-DOF mechanical system with set-valued Coulomb friction, eq. (original).

Original (unshifted) coordinates throughout::

    d(delta)/dt = |v|,   du/dt = v,   M dv/dt = -K u - H v - F_r + f_ext(t),

with the friction of eq. (Fr) + (Coulomb) per element ``i``:

* slipping (v_i != 0): F_r,i = sign(v_i) mu_i(delta_i) A_i sigma'_i(p)   (kinetic value),
* stuck (v_i = 0): F_r,i is whatever keeps v_i = 0, as long as |F_r,i| <= F_s,i with the
  static threshold F_s,i = mu_static,i(delta_i) A_i sigma'_i(p).

The effective normal stress is sigma'(p) = sigma' - C_p p (Terzaghi; the paper's sign: a
negative pressure withdraws fluid and strengthens the fault).  It is clamped at zero: a fault
cannot carry a tensile effective stress in this model, so a pressure that would make it
negative leaves the element frictionless (``effective_stress`` documents and applies the
clamp; the closed loop counts how often it is hit).

``external_force`` is a callable ``t -> (n,)`` (e.g. a moving belt written in the belt frame).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from passivity_cert.model.friction import FrictionLaw

if TYPE_CHECKING:
    from passivity_cert.model.parameters import ParameterSet

__all__ = ["FrictionSystem", "ModelError", "shifted_origin"]


class ModelError(ValueError):
    """Invalid system definition; ``field`` names the offending input."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field


def _matrix(value: ArrayLike, field: str, n: int | None) -> NDArray[np.float64]:
    """``value`` as a read-only float matrix: a read-only float64 array (a parameter set's
    frozen matrices) is shared, not copied (at n = 10,000 a plant and its nominal model
    would otherwise copy 4.8 GB)."""
    try:
        if (isinstance(value, np.ndarray) and value.dtype == np.float64
                and not value.flags.writeable):
            arr = value
        else:
            arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelError(field, "expected a numeric matrix") from None
    if arr.ndim == 0 and n is None:
        arr = arr.reshape(1, 1)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or (n is not None and arr.shape[0] != n):
        want = "a square matrix" if n is None else f"a {n}x{n} matrix"
        raise ModelError(field, f"expected {want} (2-D array), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelError(field, "expected finite entries")
    arr.setflags(write=False)
    return arr


def _vector(value: ArrayLike, field: str, n: int) -> NDArray[np.float64]:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelError(field, "expected a number or a vector") from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ModelError(field, f"expected a number or a vector of length {n}, "
                                  f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelError(field, "expected finite entries")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class FrictionSystem:
    """Mechanical system with set-valued friction, eq. (original) + (Fr) + (Coulomb).

    Parameters
    ----------
    mass, stiffness, viscosity : array_like (n, n)
        M (symmetric positive definite), K^or and H^or of eq. (original)/(Fe).
    friction : FrictionLaw
        The coefficient law mu(delta) (kinetic) and mu_static(delta) (stick threshold).
    normal_stress : array_like (n,) or float
        Effective normal stress sigma' at zero control pressure (Pa).
    area : array_like (n,) or float
        Element areas A_i (m^2); 1 per element for the per-unit-area fault model.
    external_force : callable or None
        ``t -> (n,)`` extra applied force f_ext(t).
    relation_matrix : array_like (n, q) or None
        C_p: the element pressures are C_p p.  None: no pressure input (q = 0).
    name : str
        Label for reports.
    """

    mass: NDArray[np.float64]
    stiffness: NDArray[np.float64]
    viscosity: NDArray[np.float64]
    friction: FrictionLaw
    normal_stress: NDArray[np.float64]
    area: NDArray[np.float64] | float = 1.0
    external_force: Callable[[float], NDArray[np.float64]] | None = None
    relation_matrix: NDArray[np.float64] | None = None
    name: str = ""

    def __post_init__(self) -> None:
        mass = _matrix(self.mass, "mass", None)
        n = mass.shape[0]
        if not np.allclose(mass, mass.T, rtol=1e-12, atol=0.0):
            raise ModelError("mass", "expected a symmetric matrix")
        try:
            np.linalg.cholesky(mass)
        except np.linalg.LinAlgError:
            raise ModelError("mass", "expected a positive definite matrix") from None
        object.__setattr__(self, "mass", mass)
        object.__setattr__(self, "stiffness", _matrix(self.stiffness, "stiffness", n))
        object.__setattr__(self, "viscosity", _matrix(self.viscosity, "viscosity", n))
        if not isinstance(self.friction, FrictionLaw):
            raise ModelError("friction", f"expected a FrictionLaw (e.g. Coulomb(mu)), got "
                                           f"{type(self.friction).__name__}")
        self._check_friction(n)
        for key in ("normal_stress", "area"):
            object.__setattr__(self, key, _vector(getattr(self, key), key, n))
        if np.any(self.normal_stress < 0):
            raise ModelError("normal_stress", "expected non-negative effective normal stresses "
                                              "sigma' (Pa); a tensile stress is not modelled")
        if np.any(self.area <= 0):
            raise ModelError("area", "expected positive element areas")
        if self.external_force is not None and not callable(self.external_force):
            raise ModelError("external_force", "expected a callable t -> array of length n")
        if self.relation_matrix is not None:
            try:
                cp = np.array(self.relation_matrix, dtype=float)
            except (TypeError, ValueError):
                raise ModelError("relation_matrix", "expected a numeric matrix") from None
            if cp.ndim != 2 or cp.shape[0] != n:
                raise ModelError("relation_matrix", f"expected an {n} x q matrix, got shape "
                                                      f"{cp.shape}")
            if not np.all(np.isfinite(cp)):
                raise ModelError("relation_matrix", "expected finite entries")
            cp.setflags(write=False)
            object.__setattr__(self, "relation_matrix", cp)
        if not isinstance(self.name, str):
            raise ModelError("name", f"expected a str, got {type(self.name).__name__}")

    def _check_friction(self, n: int) -> None:
        """The law evaluates to n finite, non-negative coefficients (at zero slip)."""
        zero = np.zeros(n)
        for what in ("mu", "mu_static"):
            try:
                coef = np.broadcast_to(np.asarray(getattr(self.friction, what)(zero),
                                                  dtype=float), (n,))
            except (TypeError, ValueError):
                raise ModelError("friction", f"expected scalar or per-element parameters of "
                                             f"length {n}; {what}(0) does not give {n} "
                                             f"coefficients") from None
            if not np.all(np.isfinite(coef)) or np.any(coef < 0):
                raise ModelError("friction", f"expected finite non-negative coefficients, "
                                             f"got {what}(0) = {coef}")

    # ------------------------------------------------------------------ sizes
    @property
    def n(self) -> int:
        """Number of elements (degrees of freedom)."""
        return self.mass.shape[0]

    @property
    def q(self) -> int:
        """Number of pressure inputs (0 without a relation matrix)."""
        return 0 if self.relation_matrix is None else self.relation_matrix.shape[1]

    @cached_property
    def mass_is_diagonal(self) -> bool:
        """Whether M is diagonal (the fault's M = rho L_y I): modes then need no factorisation."""
        return bool(np.count_nonzero(self.mass - np.diag(np.diag(self.mass))) == 0)

    @cached_property
    def mass_inverse(self) -> NDArray[np.float64]:
        """M^{-1} (dense; for a diagonal M the reciprocals, which LAPACK's inverse equals
        bitwise, without its O(n^3) factorisation)."""
        if self.mass_is_diagonal:
            inv = np.diag(1.0 / np.diag(self.mass))
        else:
            inv = np.linalg.inv(self.mass)
            inv = 0.5 * (inv + inv.T)
        inv.setflags(write=False)
        return inv

    # ---------------------------------------------------------- constructors
    @classmethod
    def from_parameters(cls, params: ParameterSet, *, nominal: bool = False) -> FrictionSystem:
        """The plant of a ``ParameterSet`` (``nominal=True``: the observer's model M0, K0, H0)."""
        if nominal:
            mass, stiffness, viscosity = (params.nominal_mass, params.nominal_stiffness,
                                          params.nominal_viscosity)
        else:
            mass, stiffness, viscosity = params.mass, params.stiffness, params.viscosity
        return cls(mass=mass, stiffness=stiffness, viscosity=viscosity,
                   friction=params.friction, normal_stress=params.normal_stress,
                   area=params.area, relation_matrix=params.relation_matrix,
                   name=params.name + (" (nominal)" if nominal else ""))

    # ---------------------------------------------------------------- forces
    def element_pressure(self, pressure: ArrayLike | None) -> NDArray[np.float64]:
        """C_p p (n,); zeros when ``pressure`` is None."""
        if pressure is None:
            return np.zeros(self.n)
        if self.relation_matrix is None:
            raise ModelError("pressure", "this system has no relation_matrix (q = 0), so it "
                                           "cannot take a pressure input")
        return self.relation_matrix @ np.asarray(pressure, dtype=float)

    def effective_stress(self, pressure: ArrayLike | None = None) -> NDArray[np.float64]:
        """sigma' - C_p p, clamped at 0 (no tensile effective stress; see module docstring)."""
        return np.maximum(self.normal_stress - self.element_pressure(pressure), 0.0)

    def slip_threshold(self, slip: ArrayLike,
                       pressure: ArrayLike | None = None) -> NDArray[np.float64]:
        """Static threshold F_s = mu_static(delta) A sigma'(p) per element (eq. Fr)."""
        return self.friction.mu_static(slip) * self.area * self.effective_stress(pressure)

    def kinetic_friction(self, slip: ArrayLike,
                         pressure: ArrayLike | None = None) -> NDArray[np.float64]:
        """|F_r| while slipping: mu(delta) A sigma'(p) per element (eq. Coulomb)."""
        return self.friction.mu(slip) * self.area * self.effective_stress(pressure)

    def applied_force(self, t: float, u: ArrayLike, v: ArrayLike) -> NDArray[np.float64]:
        """F_e^or(u, v) + f_ext(t) = -K u - H v + f_ext(t) (eq. Fe)."""
        force = -self.stiffness @ np.asarray(u, dtype=float) - self.viscosity @ np.asarray(v)
        if self.external_force is not None:
            force = force + self.external(t)
        return force

    def external(self, t: float) -> NDArray[np.float64]:
        """f_ext(t) (zeros without an external force)."""
        if self.external_force is None:
            return np.zeros(self.n)
        try:
            force = np.asarray(self.external_force(t), dtype=float)
        except (TypeError, ValueError):
            raise ModelError("external_force", f"expected the callable to return numbers, "
                                               f"at t = {t:g}") from None
        if force.ndim == 0:
            force = np.full(self.n, float(force))
        if force.shape != (self.n,):
            raise ModelError("external_force", f"expected the callable to return an array of "
                                               f"length {self.n}, got shape {force.shape} at "
                                               f"t = {t:g}")
        if not np.all(np.isfinite(force)):
            raise ModelError("external_force", f"expected finite values, got non-finite at "
                                               f"t = {t:g}")
        return force


def shifted_origin(params: ParameterSet) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                   NDArray[np.float64]]:
    """The equilibrium (delta*, u*, v* = 0) of eq. (shift) in original coordinates.

    delta* = delta_0 (``initial_slip``) and u* solves -K^or u* = F_s* (the fault is loaded
    exactly to the verge of slip, Section 3), so the shifted state x = 0 of Assumption A1 is
    the original state returned here.
    """
    u_star = -np.linalg.solve(params.stiffness, params.equilibrium_friction)
    return np.array(params.initial_slip, dtype=float), u_star, np.zeros(params.n)
