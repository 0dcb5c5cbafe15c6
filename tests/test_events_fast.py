"""The event-driven integrator's fast paths: the reordered mode layout (O(n) per mode change),
the applied force in closed form on the dense output, the Schur-complement LU of Radau's
systems; each against the plain computation, and the event sequence against closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import Radau
from scipy.integrate._ivp.radau import MU_COMPLEX, MU_REAL, RadauDenseOutput
from scipy.sparse import csc_matrix

import sim
from sim.event_location import FullDense
from sim.jacobian import mode_jacobian, schur_factor, schur_solve, use_zero_jacobian
from sim.modes import ModeDynamics, ModeLayout, symmetric_matvec


def coupled_system(n: int, seed: int, diagonal_mass: bool = True,
                   external: bool = True) -> sim.FrictionSystem:
    """A random n-element system with a non-symmetric K, dense H and f_ext(t)."""
    rng = np.random.default_rng(seed)
    stiffness = np.eye(n) * 4.0 + 0.3 * rng.standard_normal((n, n))
    viscosity = 0.1 * np.eye(n) + 0.02 * rng.standard_normal((n, n))
    if diagonal_mass:
        mass = np.diag(rng.uniform(1.0, 2.0, n))
    else:
        a = rng.standard_normal((n, n))
        mass = np.eye(n) * n + 0.3 * (a + a.T)
    weights = rng.standard_normal(n)
    return sim.FrictionSystem(mass=mass, stiffness=stiffness, viscosity=viscosity,
                              friction=sim.SlipWeakening(0.6, -0.1, 0.05),
                              normal_stress=rng.uniform(1.0, 3.0, n),
                              external_force=(lambda t: weights * np.sin(t)) if external
                              else None)


def random_modes(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.choice(np.array([-1, 0, 1], np.int8), size=n)


def test_layout_blocks_and_frozen_load_equal_the_recomputed_ones():
    n = 12
    system = coupled_system(n, 0)
    rng = np.random.default_rng(1)
    u = rng.standard_normal(n)
    layout = ModeLayout(system, u)
    for _ in range(40):
        modes = random_modes(rng, n)
        moved = rng.random(n) < 0.2  # also stuck elements at a new displacement
        u = np.where(moved, rng.standard_normal(n), u)
        layout.arrange(modes, u)
        S, T = layout.order[:layout.ns], layout.order[layout.ns:]
        assert set(S) == set(np.flatnonzero(modes)) and set(T) == set(np.flatnonzero(modes == 0))
        k_s, h_s, k_ss, h_ss = layout.blocks()
        rows = layout.order
        np.testing.assert_array_equal(k_s, system.stiffness[np.ix_(rows, S)])
        np.testing.assert_array_equal(h_s, system.viscosity[np.ix_(rows, S)])
        np.testing.assert_array_equal(k_ss, system.stiffness[np.ix_(S, S)])
        np.testing.assert_array_equal(h_ss, system.viscosity[np.ix_(S, S)])
        exact = -system.stiffness[np.ix_(rows, T)] @ u[T]
        np.testing.assert_allclose(layout.frozen, exact, rtol=0, atol=1e-12)


@pytest.mark.parametrize("diagonal_mass", [True, False])
def test_mode_forces_from_the_layout_and_the_cubic_equal_the_full_products(diagonal_mass):
    n = 9
    system = coupled_system(n, 2, diagonal_mass)
    rng = np.random.default_rng(3)
    y0 = np.concatenate([rng.uniform(0, 0.1, n), rng.standard_normal(n),
                         rng.standard_normal(n)])
    layout = ModeLayout(system, y0[n:2 * n])
    for _ in range(5):
        modes = random_modes(rng, n)
        dyn = ModeDynamics(system, modes, y0, layout=layout)
        ns = dyn.ns
        x_old = dyn.reduce(dyn.base)
        Q = rng.standard_normal((2 * ns, 3))
        dense = FullDense(dyn, RadauDenseOutput(0.3, 0.8, x_old, Q))
        ts = np.linspace(0.3, 0.8, 7)
        Y = dense(ts)
        plain = np.array([system.applied_force(t, yk[n:2 * n], yk[2 * n:3 * n])
                          for t, yk in zip(ts, Y, strict=True)])
        np.testing.assert_allclose(dyn.applied(ts, Y), plain, rtol=1e-13, atol=1e-12)
        cubic = dense.applied(ts)
        needed = dyn.stuck if diagonal_mass else np.arange(n)
        np.testing.assert_allclose(cubic[:, needed], plain[:, needed], rtol=1e-13, atol=1e-12)
        S = dyn.slipping
        viscous = Y[:, 2 * n:3 * n] @ system.viscosity.T
        np.testing.assert_allclose(dense.viscous(ts), viscous[:, S], rtol=1e-13, atol=1e-12)
        # the event function with the closed-form force equals the one from the full products
        with_cubic = dyn.event_values(ts, Y, cubic)
        friction, threshold, _ = dyn.forces(ts, Y, plain)
        g = threshold * (1 + 1e-12) - np.abs(friction)
        g[:, S] = dyn.sign[S] * Y[:, 2 * n + S]
        np.testing.assert_allclose(with_cubic[:, :n], g, rtol=1e-12, atol=1e-11)
        for i in dyn.stuck:
            value = dyn.event_value(ts[3], Y[3], int(i), cubic[3])
            assert value == pytest.approx(g[3, i], rel=1e-12, abs=1e-11)
            assert dyn.event_value(ts[3], Y[3], int(i)) == pytest.approx(g[3, i], rel=1e-12,
                                                                         abs=1e-11)


def test_a_mode_refuses_a_layout_rearranged_for_another_mode():
    n = 4
    system = coupled_system(n, 4)
    y0 = np.zeros(3 * n)
    layout = ModeLayout(system, y0[n:2 * n])
    old = ModeDynamics(system, np.array([1, 1, 0, 0], np.int8), y0, layout=layout)
    old.rhs(0.0, old.reduce(y0))
    ModeDynamics(system, np.array([1, 0, 0, 0], np.int8), y0, layout=layout)
    with pytest.raises(RuntimeError, match="re-arranged"):
        old.rhs(0.0, old.reduce(y0))
    same = ModeDynamics(system, np.array([1, 0, 0, 0], np.int8), y0, layout=layout)
    same.rhs(0.0, same.reduce(y0))  # the same mode again: no re-arrangement


@pytest.mark.parametrize("mu", [MU_REAL, MU_COMPLEX])
def test_schur_complement_solve_equals_the_dense_solve(mu):
    n = 7
    system = coupled_system(n, 5, external=False)
    rng = np.random.default_rng(6)
    modes = np.array([1, -1, 1, 0, 1, 1, -1], np.int8)
    y0 = np.concatenate([rng.uniform(0, 0.1, n), rng.standard_normal(n),
                         rng.standard_normal(n)])
    dyn = ModeDynamics(system, modes, y0)
    x = dyn.reduce(dyn.base)
    J = mode_jacobian(dyn, 0.0, x)
    h = 0.01
    matrix = mu / h * np.eye(x.size) - J
    b = rng.standard_normal(x.size) + (1j * rng.standard_normal(x.size)
                                       if np.iscomplexobj(matrix) else 0.0)
    np.testing.assert_allclose(schur_solve(schur_factor(matrix.copy()), b),
                               np.linalg.solve(matrix, b), rtol=1e-12, atol=1e-14)


def test_uncoupled_oscillators_stick_at_their_closed_form_times_in_any_index_order():
    """n free Coulomb oscillators released at rest from x0 in (F/k, 3F/k): each slips back
    for half a period, pi / omega_i, and sticks for good at x = 2 F/k - x0.  The stops come in
    an order unrelated to the element index, so every stick moves an element in the layout;
    the uncoupled K keeps the closed forms exact."""
    omega = np.array([1.3, 0.7, 2.1, 1.0, 1.7, 0.9, 2.5, 1.1])
    n = omega.size
    friction = 1.0
    x0 = 2.0 * friction / omega**2 + np.linspace(0.1, 0.6, n) / omega**2
    system = sim.FrictionSystem(mass=np.eye(n), stiffness=np.diag(omega**2),
                                viscosity=np.zeros((n, n)), friction=sim.Coulomb(friction),
                                normal_stress=1.0)
    for jacobian in ("dense", "none"):
        res = sim.simulate(system, (0.0, 10.0), (0.0, x0, 0.0), method="events", rtol=1e-10,
                           atol=1e-13, jacobian=jacobian)
        assert res.status == "success"
        assert [e.transition for e in res.events] == ["stick"] * n
        assert [e.element for e in res.events] == list(np.argsort(-omega))
        np.testing.assert_allclose([e.time for e in res.events], np.sort(np.pi / omega),
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(res.displacement[-1], 2 * friction / omega**2 - x0,
                                   rtol=0, atol=1e-9)


def test_relabelled_elements_give_the_relabelled_run():
    """The layout orders the slipping elements by the history of their mode changes, so a
    relabelling of the elements changes every block and product order: a coupled chain
    (non-symmetric K, dense H, f_ext, slip weakening) run in two labellings must give the same
    events and states, element for element."""
    n = 6
    system = coupled_system(n, 7)
    rng = np.random.default_rng(8)
    u0, v0 = 0.5 * rng.standard_normal(n), rng.standard_normal(n)
    perm = np.array([3, 0, 5, 1, 4, 2])
    mass, stiffness, viscosity = (np.asarray(a)[np.ix_(perm, perm)] for a in
                                  (system.mass, system.stiffness, system.viscosity))
    law = system.friction
    weights = system.external(np.pi / 2)[perm]
    relabelled = sim.FrictionSystem(mass=mass, stiffness=stiffness, viscosity=viscosity,
                                    friction=law, normal_stress=system.normal_stress[perm],
                                    external_force=lambda t: weights * np.sin(t))
    t_span = (0.0, 3.0)
    res = sim.simulate(system, t_span, (0.0, u0, v0), method="events", rtol=1e-10,
                       atol=1e-12, t_eval=[3.0])
    other = sim.simulate(relabelled, t_span, (0.0, u0[perm], v0[perm]), method="events",
                         rtol=1e-10, atol=1e-12, t_eval=[3.0])
    assert res.status == other.status == "success" and len(res.events) > n
    assert [(perm[e.element], e.transition) for e in other.events] == [
        (e.element, e.transition) for e in res.events]
    np.testing.assert_allclose([e.time for e in other.events], [e.time for e in res.events],
                               rtol=0, atol=1e-8)
    np.testing.assert_allclose(other.displacement[-1], res.displacement[-1][perm], atol=1e-8)
    np.testing.assert_allclose(other.slip[-1], res.slip[-1][perm], atol=1e-8)


def test_crossing_candidates_exclude_only_elements_that_cannot_cross():
    """A stuck element left out of the step's force evaluation keeps a positive margin at
    every point of the step (its force recomputed from the full products)."""
    n = 30
    system = coupled_system(n, 9, external=False)
    rng = np.random.default_rng(10)
    y0 = np.concatenate([rng.uniform(0, 0.1, n), rng.standard_normal(n),
                         rng.standard_normal(n)])
    excluded = 0
    for scale in (1e-4, 1e-3, 1e-2, 1e-1):
        modes = random_modes(rng, n)
        dyn = ModeDynamics(system, modes, y0)
        x_old = dyn.reduce(dyn.base)
        Q = scale * rng.standard_normal((2 * dyn.ns, 3))
        force = dyn.applied(0.0, dyn.base)[0]
        margins = dyn.event_values(0.0, dyn.base, force[None, :])[0, :n]
        rows = dyn.crossing_candidates(margins, force, Q)
        assert set(rows) <= set(dyn.stuck)
        dense = FullDense(dyn, RadauDenseOutput(0.0, 1.0, x_old, Q), force, margins)
        ts = np.linspace(0.0, 1.0, 201)
        Y = dense(ts)
        plain = np.array([system.applied_force(t, yk[n:2 * n], yk[2 * n:3 * n])
                          for t, yk in zip(ts, Y, strict=True)])
        g = dyn.event_values(ts, Y, plain)[:, :n]
        left_out = np.setdiff1d(dyn.stuck, rows)
        assert np.all(g[:, left_out] > 0)
        excluded += left_out.size
        cubic = dense.applied(ts)
        np.testing.assert_allclose(cubic[:, rows], plain[:, rows], rtol=1e-13, atol=1e-12)
        assert np.all(np.isnan(cubic[:, left_out]))
    assert excluded > 0  # the small steps leave elements out


def test_symmetric_matvec_on_a_leading_block_equals_the_product():
    rng = np.random.default_rng(11)
    a = rng.standard_normal((40, 40))
    a = a + a.T
    for size in (1, 17, 40):
        block = a[:size, :size]
        x = rng.standard_normal(size)
        np.testing.assert_allclose(symmetric_matvec(block, x), block @ x, rtol=1e-13,
                                   atol=1e-13)
    with pytest.raises(ValueError, match="unit column stride"):
        symmetric_matvec(a[:, ::2][:20], rng.standard_normal(20))


def test_zero_jacobian_solve_takes_the_same_steps_as_the_sparse_lu():
    """Radau with the zero Jacobian: dividing by c instead of scipy's sparse LU of c I."""
    a = np.array([[0.0, 1.0], [-4.0, -0.3]])

    def run(replace: bool) -> tuple[list[float], np.ndarray]:
        solver = Radau(lambda t, x: a @ x + np.sin(t), 0.0, np.array([1.0, 0.0]), 5.0,
                       rtol=1e-8, atol=1e-10, jac=csc_matrix((2, 2)))
        if replace:
            use_zero_jacobian(solver)
        times = []
        while solver.status == "running":
            solver.step()
            times.append(solver.t)
        return times, solver.y

    plain, fast = run(False), run(True)
    np.testing.assert_allclose(fast[0], plain[0], rtol=1e-12)
    np.testing.assert_allclose(fast[1], plain[1], rtol=1e-12, atol=1e-14)
    solver = Radau(lambda t, x: a @ x, 0.0, np.ones(2), 1.0, jac=csc_matrix(a))
    with pytest.raises(ValueError, match="not zero"):
        use_zero_jacobian(solver)


def test_a_mode_seeded_with_the_applied_force_takes_its_first_right_hand_side_from_it(
        monkeypatch):
    """``ModeDynamics(applied=f)`` at an event: the first right-hand side at y0 and the
    applied force there come from f (minus f_ext(t0)) without the products K_SS u_S,
    H_SS v_S; any other state is computed."""
    n = 10
    system = coupled_system(n, 12)
    rng = np.random.default_rng(13)
    y0 = np.concatenate([rng.uniform(0, 0.1, n), rng.standard_normal(n),
                         rng.standard_normal(n)])
    modes = np.array([1, 0, -1, 1, 1, 0, -1, 1, 0, 1], np.int8)
    t0 = 0.7
    moving = y0.copy()
    y0[2 * n + np.flatnonzero(modes == 0)] = 0.0  # a mode's start: the stuck elements at rest
    force = system.applied_force(t0, y0[n:2 * n], y0[2 * n:3 * n])
    plain = ModeDynamics(system, modes, y0, t0=t0)
    layout = ModeLayout(system, y0[n:2 * n])
    seeded = ModeDynamics(system, modes, y0, t0=t0, layout=layout, applied=force)
    x = seeded.reduce(seeded.base)

    def no_products(*_: object) -> None:
        raise AssertionError("the seeded state needs no products")

    monkeypatch.setattr(layout, "slipping_load", no_products)
    np.testing.assert_allclose(seeded.rhs(t0, x), plain.rhs(t0, x), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(seeded.applied(t0, seeded.base)[0], force, rtol=1e-13,
                               atol=1e-13)
    with pytest.raises(AssertionError, match="no products"):
        seeded.rhs(t0, x + 1e-3)
    # stuck elements moving in y0: the force there is not the mode's start force
    stale = system.applied_force(t0, moving[n:2 * n], moving[2 * n:3 * n])
    other = ModeDynamics(system, modes, moving, t0=t0, layout=layout, applied=stale)
    with pytest.raises(AssertionError, match="no products"):
        other.rhs(t0, other.reduce(other.base))


@pytest.mark.parametrize("diagonal_mass", [True, False])
@pytest.mark.parametrize("law", [sim.StaticKinetic(np.linspace(0.6, 0.8, 8), 0.4),
                                 sim.SlipWeakening(0.6, -0.1, np.linspace(0.02, 0.05, 8))])
def test_event_values_are_the_threshold_margins_and_the_slipping_velocities(diagonal_mass,
                                                                            law):
    """Columns 0..n-1 of the event function from their definition: F_s,i (1 + slack) - |r_i|
    with the *static* threshold for stuck elements (r_T = f_T - M_TS M_SS^-1 (f_S - F_S)),
    s_i v_i for slipping ones; a static coefficient above the kinetic one tells them apart,
    slip weakening thresholds that move with the stuck slips."""
    n = 8
    base = coupled_system(n, 14, diagonal_mass, external=False)
    system = sim.FrictionSystem(mass=base.mass, stiffness=base.stiffness,
                                viscosity=base.viscosity, friction=law,
                                normal_stress=base.normal_stress)
    rng = np.random.default_rng(15)
    y0 = np.concatenate([rng.uniform(0, 0.1, n), rng.standard_normal(2 * n)])
    modes = np.array([0, 1, -1, 0, 1, 0, 0, -1], np.int8)
    dyn = ModeDynamics(system, modes, y0)
    S, T = dyn.slipping, dyn.stuck
    Y = dyn.full(rng.standard_normal((2 * S.size, 3)))  # states of the mode
    ts = np.array([0.0, 0.1, 0.2])
    g = dyn.event_values(ts, Y)[:, :n]
    # and with the stuck slips off the mode's frozen ones (thresholds not the mode's)
    off = Y.copy()
    off[:, T] += 0.01
    ts, Y = np.concatenate([ts, ts]), np.concatenate([Y, off])
    g = np.concatenate([g, dyn.event_values(ts[3:], off)[:, :n]])
    for k, y in enumerate(Y):
        f = system.applied_force(ts[k], y[n:2 * n], y[2 * n:3 * n])
        kinetic = modes * system.kinetic_friction(y[:n])
        M = system.mass
        r = f[T] - M[np.ix_(T, S)] @ np.linalg.solve(M[np.ix_(S, S)], f[S] - kinetic[S])
        threshold = system.slip_threshold(y[:n])
        np.testing.assert_allclose(g[k, T], threshold[T] * (1 + 1e-12) - np.abs(r),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(g[k, S], modes[S] * y[2 * n + S])


@pytest.mark.parametrize("diagonal_mass", [True, False])
def test_the_mass_inverse_is_lapacks(diagonal_mass):
    system = coupled_system(9, 16, diagonal_mass)
    inv = np.linalg.inv(system.mass)
    if diagonal_mass:
        np.testing.assert_array_equal(system.mass_inverse, inv)
    else:
        np.testing.assert_allclose(system.mass_inverse, 0.5 * (inv + inv.T), rtol=1e-15)
    np.testing.assert_allclose(system.mass_inverse @ system.mass, np.eye(9), atol=1e-13)
