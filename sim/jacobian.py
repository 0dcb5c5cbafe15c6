"""Analytic Jacobian of the vector field of one stick/slip mode (``sim.modes.ModeDynamics``).

On the reduced state x = [u_S, v_S, z] of a mode (S the slipping set, the stuck elements
frozen, delta_S = delta_S0 + s_S (u_S - u_S0)) the field is::

    du_S/dt = v_S,
    dv_S/dt = M_SS^{-1} (-K_SS u_S - K_ST u_T - H_SS v_S + f_ext,S(t)
                          - s_S mu(delta_S) A_S sigma'_S(p)),
    dz/dt   = controller.state_derivative(t, delta, u, v, z),

so its Jacobian is exact in closed form for the plant:
d(dv_S)/du_S = -M_SS^{-1} (K_SS + diag(mu'(delta_S) A_S sigma'_S))  (d delta_S/du_S = s_S, and
s_S^2 = 1), d(dv_S)/dv_S = -M_SS^{-1} H_SS, and through the pressure
d(dv_S)/dx = M_SS^{-1} diag(s mu A)_S C_p,S dp/dx (zero where the effective stress is clamped
at 0).  The controller's derivatives dp/dx and d(dz/dt)/dx are taken from its ``jacobian``
method when it has one, otherwise by forward differences on the reduced state.

Without a controller the Jacobian is J = [[0, I], [J_vu, J_vv]], so Radau's linear systems
(c I - J) x = b reduce to one ns x ns system of the Schur complement c^2 I - c J_vv - J_vu
(``use_schur_complement``): an LU of half the size (1/8 of the work) and half the work per
solve.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import Radau
from scipy.linalg.lapack import get_lapack_funcs

from sim.modes import ModeDynamics

__all__ = ["controller_derivatives", "mode_jacobian", "use_schur_complement",
           "use_zero_jacobian"]

_FD_STEP = np.sqrt(np.finfo(float).eps)


def controller_derivatives(dyn: ModeDynamics, t: float, x: NDArray) -> tuple[NDArray, NDArray]:
    """dp/dx (q, r) and d(dz/dt)/dx (k, r) of the controller at the reduced state ``x``.

    Uses ``controller.jacobian(t, slip, u, v, z)`` when the controller provides it (returning
    ``(dp/dy, dzdot/dy)`` with columns ordered as the full state, reduced here), otherwise
    forward differences.
    """
    jac = getattr(dyn.controller, "jacobian", None)
    y = dyn.full(x)
    if callable(jac):
        n, S = dyn.system.n, dyn.slipping
        dp, dz = (np.asarray(a, dtype=float) for a in jac(t, *dyn.split(y)))
        # chain rule through delta_S = delta_S0 + s (u_S - u_S0)
        cols_u = dp[:, n + S] + dp[:, S] * dyn.sign[S]
        dp_r = np.hstack([cols_u, dp[:, 2 * n + S], dp[:, 3 * n:]])
        cols_u = dz[:, n + S] + dz[:, S] * dyn.sign[S]
        dz_r = np.hstack([cols_u, dz[:, 2 * n + S], dz[:, 3 * n:]])
        return dp_r, dz_r
    p0 = dyn.pressure(t, y)
    z0 = dyn.state_derivative(t, y)
    dp = np.empty((p0.size, x.size))
    dz = np.empty((z0.size, x.size))
    for j in range(x.size):
        h = _FD_STEP * max(abs(x[j]), 1e-8)
        xj = x.copy()
        xj[j] += h
        yj = dyn.full(xj)
        dp[:, j] = (dyn.pressure(t, yj) - p0) / h
        dz[:, j] = (dyn.state_derivative(t, yj) - z0) / h
    return dp, dz


def mode_jacobian(dyn: ModeDynamics, t: float, x: NDArray) -> NDArray:
    """Dense Jacobian d(rhs)/dx (r x r) of ``dyn.rhs`` at ``(t, x)``."""
    system, S, ns = dyn.system, dyn.slipping, dyn.ns
    r = x.size
    J = np.zeros((r, r))
    J[np.arange(ns), ns + np.arange(ns)] = 1.0
    y = dyn.full(x)
    if dyn.controller is not None:
        dp, dz = controller_derivatives(dyn, t, x)
        J[2 * ns:] = dz
    if ns:
        n = system.n
        rows = ns + np.arange(ns)
        delta = y[:n]
        pressure = dyn.pressure(t, y)
        stress = system.effective_stress(pressure)[S]
        dmu = system.friction.slope(delta)[S] * system.area[S] * stress
        J[np.ix_(rows, np.arange(ns))] = -dyn.apply_minv(dyn.stiffness_ss() + np.diag(dmu))
        J[np.ix_(rows, ns + np.arange(ns))] = -dyn.apply_minv(dyn.viscosity_ss())
        if dyn.controller is not None and system.relation_matrix is not None:
            mu_a = system.friction.mu(delta)[S] * system.area[S]
            active = (system.normal_stress - system.element_pressure(pressure))[S] > 0
            dstress = -system.relation_matrix[S] * active[:, None]      # d sigma'_S / dp
            dfric = (dyn.sign[S] * mu_a)[:, None] * (dstress @ dp)       # dF_S / dx
            J[rows] -= dyn.apply_minv(dfric)
    return J


SchurFactors = tuple[NDArray, NDArray, object, NDArray, complex]
"""LU and pivots of the Schur complement, LAPACK's getrs for them, A_vu, and c."""


def schur_factor(matrix: NDArray) -> SchurFactors:
    """Factor ``matrix = c I - J`` (2 ns x 2 ns) with J = [[0, I], [J_vu, J_vv]] (a plant mode).

    The first block row reads c x_u - x_v = b_u, so x_u = (b_u + x_v) / c and the second
    block row becomes (A_vu + c A_vv) x_v = c b_v - A_vu b_u with A = c I - J: one LU of
    ns x ns.
    """
    ns = matrix.shape[0] // 2
    c = matrix[0, 0]
    a_vu = matrix[ns:, :ns].copy()
    schur = a_vu + c * matrix[ns:, ns:]
    # LAPACK directly: scipy's lu_factor / lu_solve wrappers cost more than the solve at
    # n = 100 (Radau solves ~6 times per step)
    getrf, getrs = get_lapack_funcs(("getrf", "getrs"), (schur,))
    lu, piv, info = getrf(schur, overwrite_a=True)
    if info < 0:  # pragma: no cover - an argument error, not a singular matrix
        raise ValueError(f"getrf: illegal argument {-info}")
    return lu, piv, getrs, a_vu, c


def schur_solve(factors: SchurFactors, b: NDArray) -> NDArray:
    """Solve ``matrix x = b`` with the factors of ``schur_factor``."""
    lu, piv, getrs, a_vu, c = factors
    ns = a_vu.shape[0]
    x_v, _ = getrs(lu, piv, c * b[ns:] - a_vu @ b[:ns])  # type: ignore[operator]
    return np.concatenate([(b[:ns] + x_v) / c, x_v])


def use_schur_complement(solver: Radau) -> None:
    """Make a dense-Jacobian ``Radau`` of a plant mode (reduced state [u_S, v_S], no
    controller) factor and solve its linear systems by ``schur_factor`` / ``schur_solve``.

    Radau forms c I - J with c = MU / h from the Jacobian of ``mode_jacobian``, whose first
    block row [0, I] is exact, so the reduction is exact algebra (only the rounding differs).
    """
    def factor(matrix: NDArray) -> SchurFactors:
        solver.nlu += 1
        return schur_factor(matrix)

    solver.lu, solver.solve_lu = factor, schur_solve


def use_zero_jacobian(solver: Radau) -> None:
    """Make a ``Radau`` with the zero Jacobian (fixed-point collocation, ``jacobian="none"``)
    solve its systems (c I - 0) x = b as x = b / c.

    Its matrices are scaled identities, so the solver's identity and Jacobian become the
    numbers 1 and 0: "factoring" c I - J is the number c itself, the same value as the
    diagonal of scipy's sparse matrix, without a sparse LU of a (2 ns)^2 identity (~3 ms per
    step at 2500 slipping elements) or the sparse products and difference that form it.
    """
    if solver.J.nnz:  # type: ignore[union-attr]
        raise ValueError("use_zero_jacobian: the solver's Jacobian is not zero")
    solver.I, solver.J = 1.0, 0.0  # type: ignore[assignment]

    def factor(c: complex) -> complex:
        solver.nlu += 1
        return c

    solver.lu, solver.solve_lu = factor, _divide


def _divide(c: complex, b: NDArray) -> NDArray:
    """b / c: the solve of ``use_zero_jacobian``."""
    return b / c
