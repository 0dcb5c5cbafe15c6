"""The start of Radau's collocation after an event (``sim.warm_start``): the closed-form
correction for the elements that stopped against quadrature of its definition, and the
corrected start against the new mode's own solution."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import Radau, quad_vec, solve_ivp
from scipy.integrate._ivp.radau import C as NODES
from scipy.integrate._ivp.radau import RadauDenseOutput
from scipy.sparse import csc_matrix

import sim
from sim.event_location import FullDense
from sim.jacobian import use_zero_jacobian
from sim.modes import ModeDynamics, ModeLayout
from sim.warm_start import restart_interpolant, stopped_correction


def chain(n: int, seed: int, symmetric: bool, diagonal_mass: bool) -> sim.FrictionSystem:
    """n elements coupled by K and H (random, symmetric or not), slip weakening, no f_ext."""
    rng = np.random.default_rng(seed)
    k = 0.8 * rng.standard_normal((n, n))
    h = 0.3 * rng.standard_normal((n, n))
    if symmetric:
        k, h = k + k.T, h + h.T
    stiffness = np.eye(n) * 6.0 + k
    viscosity = np.eye(n) * 2.0 + h
    if diagonal_mass:
        mass = np.diag(rng.uniform(1.0, 2.0, n))
    else:
        a = rng.standard_normal((n, n))
        mass = np.eye(n) * n + 0.3 * (a + a.T)
    return sim.FrictionSystem(mass=mass, stiffness=stiffness, viscosity=viscosity,
                              friction=sim.SlipWeakening(0.6, -0.1, 0.05),
                              normal_stress=rng.uniform(1.0, 3.0, n))


def event(system: sim.FrictionSystem, old_modes: np.ndarray, new_modes: np.ndarray,
          seed: int) -> tuple[FullDense, ModeDynamics, float, np.ndarray]:
    """A cut step of ``old_modes`` (random cubic on [0.2, 0.7]) and the mode ``new_modes``
    started at t = 0.35 from its state, the stopped elements' velocities set to zero."""
    n = system.n
    rng = np.random.default_rng(seed)
    y0 = np.concatenate([rng.uniform(0, 0.1, n), rng.standard_normal(n),
                         rng.standard_normal(n)])
    layout = ModeLayout(system, y0[n:2 * n])
    old = ModeDynamics(system, old_modes, y0, layout=layout)
    raw = RadauDenseOutput(0.2, 0.7, old.reduce(old.base),
                           rng.standard_normal((2 * old.ns, 3)))
    dense = FullDense(old, raw)
    t = 0.35
    y = dense(t)
    y[2 * n + np.flatnonzero((old_modes != 0) & (new_modes == 0))] = 0.0
    return dense, ModeDynamics(system, new_modes, y, t0=t, layout=layout), t, y


@pytest.mark.parametrize("symmetric", [True, False])
@pytest.mark.parametrize("diagonal_mass", [True, False])
def test_the_stopped_correction_is_the_double_integral_of_the_force_change(symmetric,
                                                                            diagonal_mass):
    """delta v_S(tau) = int_0^tau M_SS^-1 (K_SJ Du_J + H_SJ Dv_J), delta u_S = int delta v_S,
    Du_J(s) = u_J^old(t + s) - u_J(t), Dv_J(s) = v_J^old(t + s), by adaptive quadrature of
    the cut step's cubic (the second integral as int_0^tau (tau - s) delta a(s) ds)."""
    n = 7
    system = chain(n, 1, symmetric, diagonal_mass)
    old_modes = np.array([1, -1, 1, 0, 1, 1, -1], np.int8)
    new_modes = np.array([1, 0, 1, 1, 0, 1, -1], np.int8)  # 1 and 4 stop, 3 starts
    dense, dyn, t, y = event(system, old_modes, new_modes, 2)
    S = dyn.slipping
    J = np.array([1, 4])
    minv = np.linalg.inv(system.mass[np.ix_(S, S)])
    k_sj, h_sj = system.stiffness[np.ix_(S, J)], system.viscosity[np.ix_(S, J)]

    def accel(s: float) -> np.ndarray:
        yo = dense(t + s)
        return minv @ (k_sj @ (yo[n + J] - y[n + J]) + h_sj @ yo[2 * n + J])

    h = 0.12
    got = stopped_correction(dense, dyn, t, h)
    assert got.shape == (2 * S.size, 3)
    for k, tau in enumerate(h * NODES):
        dv = quad_vec(accel, 0.0, tau, epsabs=1e-14, epsrel=1e-12)[0]
        du = quad_vec(lambda s, tau=tau: (tau - s) * accel(s), 0.0, tau, epsabs=1e-14,
                      epsrel=1e-12)[0]
        np.testing.assert_allclose(got[S.size:, k], dv, rtol=1e-10, atol=1e-15)
        np.testing.assert_allclose(got[:S.size, k], du, rtol=1e-10, atol=1e-15)
        assert np.abs(dv).max() > 1e-6  # the correction is not negligible here


def test_nothing_is_corrected_without_a_stopped_element():
    system = chain(5, 3, True, True)
    modes = np.array([1, 1, 0, -1, 1], np.int8)
    released = np.array([1, 1, 1, -1, 1], np.int8)
    for new in (modes, released):
        dense, dyn, t, _ = event(system, modes, new, 4)
        assert not np.any(stopped_correction(dense, dyn, t, 0.1))


def test_the_restart_interpolant_passes_through_the_start_and_the_corrected_nodes():
    system = chain(6, 5, True, True)
    old_modes = np.array([1, 1, -1, 1, 0, 1], np.int8)
    new_modes = np.array([1, 0, -1, 1, 0, 1], np.int8)
    dense, dyn, t, y = event(system, old_modes, new_modes, 6)
    x_start = dyn.reduce(y)
    h = 0.08
    start = restart_interpolant(dense, dyn, t, h, x_start)
    np.testing.assert_array_equal(start(t), x_start)
    # the uncorrected prediction: the cut step's cubic on the new reduced state
    n, S = system.n, dyn.slipping
    cut = dense(t + h * NODES)
    plain = np.concatenate([cut[:, n + S], cut[:, 2 * n + S]], axis=1).T
    correction = stopped_correction(dense, dyn, t, h)
    np.testing.assert_allclose(start(t + h * NODES), plain + correction, rtol=1e-12,
                               atol=1e-13)


def stopped_step(system: sim.FrictionSystem, h: float) -> tuple[float, float]:
    """Errors of the uncorrected and the corrected start of the first step after element 2
    of a slipping chain stops, against the new mode's solution at the collocation nodes (max
    over the nodes of the tolerance-scaled error, as Radau's Newton iteration measures it)."""
    n = system.n
    modes = np.ones(n, np.int8)
    y0 = np.concatenate([np.zeros(n), 0.2 * np.ones(n), np.linspace(0.5, 1.0, n)])
    old = ModeDynamics(system, modes, y0)
    solver = Radau(old.rhs, 0.0, old.reduce(old.base), 1.0, rtol=1e-12, atol=1e-14,
                   first_step=0.05, jac=csc_matrix((2 * n, 2 * n)))
    use_zero_jacobian(solver)
    solver.step()
    dense = FullDense(old, solver.dense_output())
    t = 0.5 * solver.t
    y = dense(t)
    y[2 * n + 2] = 0.0
    new = modes.copy()
    new[2] = 0
    dyn = ModeDynamics(system, new, y, t0=t)
    x_start = dyn.reduce(y)
    truth = solve_ivp(dyn.rhs, (t, t + h), x_start, method="DOP853", rtol=1e-13, atol=1e-15,
                      t_eval=t + h * NODES).y
    scale = 1e-6 * np.abs(x_start)[:, None] + 1e-9
    corrected = restart_interpolant(dense, dyn, t, h, x_start)(t + h * NODES)
    plain = corrected.copy()
    plain[:2 * dyn.ns] -= stopped_correction(dense, dyn, t, h)
    return (float(np.max(np.abs(plain - truth) / scale)),
            float(np.max(np.abs(corrected - truth) / scale)))


@pytest.mark.parametrize("h", [0.01, 0.02])
def test_the_corrected_start_is_much_closer_to_the_new_modes_solution(h):
    system = chain(8, 7, True, True)
    plain, corrected = stopped_step(system, h)
    assert plain > 10.0  # the stop matters at this tolerance
    assert corrected < 0.05 * plain


def test_the_run_without_a_jacobian_agrees_with_the_dense_one_through_many_stops():
    """A coupled chain whose elements stop one after another: the fixed-point collocation
    (warm-started after every stop) and Newton with the mode's Jacobian give the same events
    and end state to the tolerance."""
    n = 12
    system = chain(n, 9, True, True)
    x0 = (0.0, np.linspace(0.1, 0.3, n), np.linspace(0.5, 1.0, n))
    runs = [sim.simulate(system, (0.0, 20.0), x0, method="events", rtol=1e-9, atol=1e-12,
                         jacobian=jacobian) for jacobian in ("dense", "none")]
    dense_run, fixed_point = runs
    assert dense_run.status == fixed_point.status == "success"
    assert sum(e.transition == "stick" for e in dense_run.events) >= n // 2
    assert [(e.element, e.transition) for e in fixed_point.events] == [
        (e.element, e.transition) for e in dense_run.events]
    np.testing.assert_allclose([e.time for e in fixed_point.events],
                               [e.time for e in dense_run.events], rtol=0, atol=1e-7)
    np.testing.assert_allclose(fixed_point.slip[-1], dense_run.slip[-1], rtol=0, atol=1e-7)
