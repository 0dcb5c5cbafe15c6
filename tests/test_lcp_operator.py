"""The friction LCP and the theta step on operator products (``sim.lcp_operator``,
``sim.timestepping.products``), against the dense solver and the dense step operator."""

from __future__ import annotations

from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passivity_cert.model.parameters import load_parameters
from sim import lcp_operator
from sim.controllers import build_closed_loop
from sim.lcp import solve_box_lcp
from sim.lcp_operator import (
    BlockFactors,
    KrylovFailure,
    SetSolutions,
    krylov_solve,
    solve_operator_lcp,
)
from sim.timestepping import integrate
from sim.timestepping.products import LowRank
from sim.timestepping.step import step_operator

DAY = 86400.0
ATOL = {"slip": 1e-4, "displacement": 1e-4, "velocity": 1e-6, "controller": 1e-4}


class DenseProducts:
    """A dense W as the ``StepProducts`` protocol (the oracle's matrix behind products)."""

    def __init__(self, W: np.ndarray) -> None:
        self.W = W
        self.n = W.shape[0]
        self.symmetric = bool(np.array_equal(W, W.T))
        self.diag = np.diag(W).copy()
        self._inverse = np.linalg.inv(W)
        self.factors = BlockFactors(self.n)
        self.solutions = SetSolutions()
        self.key = None

    def __matmul__(self, x):
        return self.W @ x

    def inverse_times(self, x):
        return self._inverse @ x

    def block(self, idx, inverse):
        return (self._inverse if inverse else self.W)[np.ix_(idx, idx)]

    def restricted_times(self, idx, inverse):
        return self.block(idx, inverse).__matmul__

    def block_times(self, rows, cols, x):
        return self.W[np.ix_(rows, cols)] @ x


def _problem(seed: int, n: int, skew: float):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    W = A @ A.T / n + 0.3 * np.eye(n)
    S = rng.standard_normal((n, n))
    W = W + skew * (S - S.T)  # a positive definite symmetric part (the observer's W)
    b = rng.standard_normal(n)
    hi = rng.uniform(0.05, 1.5, n)
    return W, b, -hi, hi


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 40),
       skew=st.sampled_from([0.0, 0.0, 0.05]), direct=st.booleans())
def test_operator_lcp_equals_the_dense_solution(seed, n, skew, direct):
    """Both ways of solving a set: factorised blocks (``direct``: every set) and the Krylov
    methods (none)."""
    W, b, lo, hi = _problem(seed, n, skew)
    dense = solve_box_lcp(W, b, lo, hi)
    assert dense.solved
    with mock.patch.object(lcp_operator, "direct_size", (lambda n: n) if direct
                           else (lambda n: -1)):
        res = solve_operator_lcp(DenseProducts(W), b, lo, hi)
    assert res.solved and res.residual <= 1e-9
    np.testing.assert_array_equal(res.active, dense.active)
    np.testing.assert_allclose(res.lam, dense.lam, rtol=0, atol=1e-9 * np.abs(hi).max())
    np.testing.assert_allclose(res.w, W @ res.lam + b, rtol=0, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 30))
def test_warm_start_from_the_solution_and_from_a_wrong_set(seed, n):
    W, b, lo, hi = _problem(seed, n, 0.0)
    dense = solve_box_lcp(W, b, lo, hi)
    products = DenseProducts(W)
    again = solve_operator_lcp(products, b, lo, hi, dense.lam, active0=dense.active,
                               inverse_b=products.inverse_times(b))
    assert again.solved and again.iterations <= n
    np.testing.assert_allclose(again.lam, dense.lam, atol=1e-9)
    wrong = solve_operator_lcp(products, b, lo, hi, active0=-dense.active)
    assert wrong.solved
    np.testing.assert_allclose(wrong.lam, dense.lam, atol=1e-9)


def test_a_set_rule_without_iterations_left_is_failed_with_its_residual():
    W, b, lo, hi = _problem(3, 30, 0.0)
    dense = solve_box_lcp(W, b, lo, hi)
    assert np.count_nonzero(dense.active) > 0
    # the unconstrained minimiser's set (all free) is wrong; one update cannot be checked
    res = solve_operator_lcp(DenseProducts(W), b, lo, hi, active0=np.zeros(30), max_iter=1)
    assert res.status == "failed" and res.residual > 1e-9


def test_krylov_failure_is_raised_not_returned():
    A = np.diag(np.logspace(0, 12, 200))
    with pytest.raises(KrylovFailure, match="cg stopped"):
        krylov_solve(lambda x: A @ x, np.ones(200), rtol=1e-14)
    x, its, _ = krylov_solve(lambda x: A[:5, :5] @ x, np.ones(5))
    np.testing.assert_allclose(A[:5, :5] @ x, np.ones(5), rtol=1e-11)
    assert 0 < its <= 5


@pytest.fixture(scope="module")
def paper():
    return load_parameters(None)


def _observer_operators(params, step_matrices):
    loop = build_closed_loop(params, "actuated", observer=True, step_matrices=step_matrices)
    return loop.controller.observer.op


@pytest.mark.parametrize("h", [1.0, 3e3, 2e4])
@pytest.mark.parametrize("coupled", [False, True])
def test_products_equal_the_dense_step_matrices(paper, h, coupled):
    """W (modal + Woodbury), What, diag(W), blocks, block products and G of the products
    against the dense operator, for the plant and for the observer with output injection
    (and a coupling B = I - lambda1 L1 C_m when ``coupled``)."""
    n = paper.n
    M, K, D = paper.nominal_mass, paper.nominal_stiffness, paper.nominal_viscosity
    rng = np.random.default_rng(1)
    output = np.asarray(paper.output, dtype=float)
    injection = LowRank(1e3 * rng.standard_normal((n, output.shape[0])), output)
    passive = LowRank(output.T, output, 2e3)      # L2 = C_m^T Gamma: symmetric PSD
    coupling = LowRank(rng.standard_normal((n, output.shape[0])), output, -0.3) if coupled \
        else None
    for update in (None, injection, passive):
        couple = coupling if update is not None else None
        dense = step_operator(M, K, D, couple, update)
        products = step_operator(M, K, D, couple, update, "krylov")
        W, what, _ = dense.entry(h, 1.0)
        P, _, _ = products.entry(h, 1.0)
        X = rng.standard_normal((n, 3))
        scale = np.abs(W).max()
        np.testing.assert_allclose(P @ X, W @ X, rtol=0, atol=1e-10 * scale * np.abs(X).max())
        np.testing.assert_allclose(P.inverse_times(X), what @ X, rtol=1e-14,
                                   atol=1e-14 * np.abs(what).max())
        np.testing.assert_allclose(P.diag, np.diag(W), rtol=1e-10)
        idx = np.sort(rng.choice(n, 17, replace=False))
        np.testing.assert_allclose(P.block(idx, False), W[np.ix_(idx, idx)], rtol=0,
                                   atol=1e-10 * scale)
        np.testing.assert_allclose(P.block(idx, True), what[np.ix_(idx, idx)], rtol=1e-14,
                                   atol=1e-14 * np.abs(what).max())
        x_i = X[idx, 1]
        np.testing.assert_allclose(P.restricted_times(idx, False)(x_i),
                                   W[np.ix_(idx, idx)] @ x_i, rtol=0,
                                   atol=1e-10 * scale * np.abs(x_i).max())
        np.testing.assert_allclose(P.restricted_times(idx, True)(x_i),
                                   what[np.ix_(idx, idx)] @ x_i, rtol=0,
                                   atol=1e-12 * np.abs(what).max() * np.abs(x_i).max())
        cols = np.sort(rng.choice(n, 9, replace=False))  # rows and columns overlapping
        x_c = X[cols, 2]
        np.testing.assert_allclose(P.block_times(idx, cols, x_c), W[np.ix_(idx, cols)] @ x_c,
                                   rtol=0, atol=1e-10 * scale * np.abs(x_c).max())
        assert P.symmetric == (couple is None and update is not injection)
        if P.symmetric:                   # CG's operator: x^T W y = y^T W x to rounding
            assert float(X[:, 0] @ (P @ X[:, 1])) == pytest.approx(
                float(X[:, 1] @ (P @ X[:, 0])), rel=1e-12)
        v = X[:, 0]
        np.testing.assert_allclose(products.damping_times(h, 1.0, v),
                                   dense.damping_times(h, 1.0, v), rtol=1e-13,
                                   atol=1e-13 * np.abs(dense.damping_times(h, 1.0, v)).max())
        if coupling is not None and update is not None:
            np.testing.assert_allclose(products.coupling @ v, dense.coupling @ v, rtol=1e-14)



def test_a_low_rank_update_is_symmetric_psd_only_as_u_s_ut_with_s_psd():
    """``LowRank.symmetric_psd``: U S U^T with S symmetric positive semidefinite, to rounding;
    a skew part, a negative eigenvalue or a right factor off U's span is refused."""
    rng = np.random.default_rng(4)
    n = 40
    u = rng.standard_normal((n, 1))
    assert LowRank(u, 3.0 * u.T).symmetric_psd()
    assert not LowRank(u, 3.0 * u.T, -1.0).symmetric_psd()
    assert not LowRank(u, -3.0 * u.T).symmetric_psd()
    assert not LowRank(u, rng.standard_normal((1, n))).symmetric_psd()
    assert LowRank(u, 0.0 * u.T).symmetric_psd()
    U = rng.standard_normal((n, 2))
    psd = np.array([[2.0, 1.0], [1.0, 3.0]])
    assert LowRank(U, psd @ U.T).symmetric_psd()
    assert LowRank(U, np.diag([2.0, 0.0]) @ U.T).symmetric_psd()
    assert not LowRank(U, np.array([[1.0, 2.0], [2.0, 1.0]]) @ U.T).symmetric_psd()
    skew = psd + 1e-9 * np.array([[0.0, 1.0], [-1.0, 0.0]])
    assert not LowRank(U, skew @ U.T).symmetric_psd()
    off_span = psd @ U.T + 1e-9 * rng.standard_normal((2, n))
    assert not LowRank(U, off_span).symmetric_psd()


def test_the_paper_observer_on_products_is_symmetric_like_the_dense_one(paper):
    """The paper's averaged sensor with L2 = 1 (a passive injection, no L1): both step
    operators of its observer are symmetric, so its LCPs run CG on products."""
    for step_matrices in ("dense", "krylov"):
        loop = build_closed_loop(paper, "actuated", observer=True, step_matrices=step_matrices)
        assert loop.controller.observer.op.symmetric, step_matrices


def test_krylov_needs_the_modal_structure(paper):
    M = np.array(paper.nominal_mass, dtype=float)
    M[0, 0] *= 2.0
    with pytest.raises(ValueError, match="step_matrices: 'krylov' expects"):
        step_operator(M, paper.nominal_stiffness, paper.nominal_viscosity,
                      step_matrices="krylov")
    with pytest.raises(ValueError, match="step_matrices: expected one of"):
        step_operator(M, paper.nominal_stiffness, paper.nominal_viscosity,
                      step_matrices="sparse")


@pytest.mark.parametrize("direct", [True, False])
def test_closed_loop_on_products_follows_the_dense_loop(paper, direct):
    """Ten days of the observer-fed actuated loop (slip weakening, the joint Newton, output
    injection): the same accepted steps and modes; the states within a hundredth of the step
    control's absolute tolerance (rtol atol: 1e-7); the pressures within twice the joint
    Newton's resolution newton_tol max sigma' (4.3 Pa: each run's within it of the exact
    one).  Every set of the paper's 100 elements is below ``direct_size``; without
    ``direct`` each is solved by the Krylov methods through the basis's rows, restarted from
    the set's earlier solutions."""
    runs = {}
    rtol = 1e-3
    for step_matrices in ("dense", "krylov"):
        loop = build_closed_loop(paper, "actuated", observer=True, step_matrices=step_matrices)
        with mock.patch.object(lcp_operator, "direct_size",
                               lcp_operator.direct_size if direct else (lambda n: -1)):
            runs[step_matrices] = integrate(loop.plant, (0.0, 10 * DAY), loop.initial_state,
                                            controller=loop.controller, rtol=rtol, atol=ATOL,
                                            h0=1.0, h_max=2e4, step_matrices=step_matrices)
    dense, krylov = runs["dense"], runs["krylov"]
    assert dense.status == krylov.status == "success"
    np.testing.assert_array_equal(krylov.t, dense.t)
    np.testing.assert_array_equal(krylov.modes, dense.modes)
    np.testing.assert_allclose(krylov.slip, dense.slip, rtol=0, atol=1e-2 * rtol * ATOL["slip"])
    n, q = paper.n, paper.q
    resolution = 2 * 1e-7 * float(np.max(paper.normal_stress))
    blocks = {"estimate": (slice(0, 3 * n), 1e-2 * rtol * ATOL["controller"]),
              "integral": (slice(3 * n, 3 * n + q), 1e-2 * rtol * ATOL["controller"]),
              "actuator": (slice(3 * n + q, 3 * n + 2 * q), resolution)}
    for name, (cols, atol) in blocks.items():
        np.testing.assert_allclose(krylov.controller_state[:, cols],
                                   dense.controller_state[:, cols], rtol=0, atol=atol,
                                   err_msg=name)
    np.testing.assert_allclose(krylov.pressure, dense.pressure, rtol=0, atol=resolution)


def test_earthquake_on_products_follows_the_dense_step(paper):
    """The plant alone from just past the verge of slip (the uncontrolled earthquake), time
    stepped with the slip-dependent thresholds solved exactly at the end of each step (the
    active-set Newton on What's blocks by MINRES against the dense solve): the same rupture
    (peak 0.122 m/s at 8 s) within 1e-6 of its range, far inside the run's rtol 1e-4
    (measured: 7e-9 in slip, 1.1e-8 in velocity)."""
    from sim.system import FrictionSystem, shifted_origin

    plant = FrictionSystem.from_parameters(paper)
    d_star, u_star, v_star = shifted_origin(paper)
    x0 = (d_star, (1 + 1e-5) * u_star, v_star)
    t_eval = np.linspace(0.0, 9.0, 19)
    runs = {sm: integrate(plant, (0.0, 9.0), x0, rtol=1e-4, t_eval=t_eval, step_matrices=sm)
            for sm in ("dense", "krylov")}
    dense, krylov = runs["dense"], runs["krylov"]
    assert dense.status == krylov.status == "success"
    assert dense.counters["frozen_thresholds"] == krylov.counters["frozen_thresholds"] == 0
    assert np.abs(dense.velocity).max() > 0.1  # the rupture is in the window
    for name in ("slip", "velocity"):
        ref = getattr(dense, name)
        np.testing.assert_allclose(getattr(krylov, name), ref, rtol=0,
                                   atol=1e-6 * np.abs(ref - ref[0]).max(), err_msg=name)


@pytest.mark.parametrize("h", [0.01, 0.1])
@pytest.mark.parametrize("amplitude", [1e-4, 1e-2])
def test_partial_slip_step_by_the_active_set_newton(paper, monkeypatch, h, amplitude):
    """One step from a randomly overloaded fault (about 60 of 100 elements slip): the
    slip-dependent thresholds solved by the active-set Newton method on products give the
    dense step's modes, velocities and impulses (the stuck ones from What v1 - r)."""
    from sim.system import FrictionSystem, shifted_origin
    from sim.timestepping import step

    plant = FrictionSystem.from_parameters(paper)
    d_star, u_star, _ = shifted_origin(paper)
    u0 = u_star * (1 + amplitude * np.random.default_rng(7).uniform(0, 1, paper.n))
    strength = plant.area * plant.effective_stress(None)
    calls = []
    newton = step._active_set_newton
    monkeypatch.setattr(step, "_active_set_newton",
                        lambda *a, **k: calls.append(1) or newton(*a, **k))
    out = {}
    for sm in ("dense", "krylov"):
        op = step.step_operator(plant.mass, plant.stiffness, plant.viscosity, step_matrices=sm)
        out[sm] = step.theta_step(op, h, 1.0, d_star, u0, np.zeros(paper.n),
                                  np.zeros(paper.n, np.int8), None, plant.friction, strength)
    dense, krylov = out["dense"], out["krylov"]
    assert len(calls) == 2 and dense.exact and krylov.exact
    assert 0 < np.count_nonzero(dense.modes) < paper.n
    np.testing.assert_array_equal(krylov.modes, dense.modes)
    np.testing.assert_allclose(krylov.v, dense.v, rtol=0, atol=1e-9 * np.abs(dense.v).max())
    np.testing.assert_allclose(krylov.impulse, dense.impulse, rtol=0,
                               atol=1e-9 * np.abs(dense.impulse).max())


@pytest.mark.parametrize("step_matrices", ["dense", "krylov"])
def test_each_lcp_of_a_step_starts_from_its_own_earlier_solution(paper, monkeypatch,
                                                                 step_matrices):
    """The joint Newton's second evaluation of a step (another pressure): the predictor LCP
    starts from the first evaluation's predictor solution and the frozen-threshold LCP from
    its frozen one (``LCPStarts``), and the step equals the one solved without them."""
    from sim.system import FrictionSystem, shifted_origin
    from sim.timestepping import step

    plant = FrictionSystem.from_parameters(paper)
    d_star, u_star, _ = shifted_origin(paper)
    u0 = u_star * (1 + 1e-2 * np.random.default_rng(7).uniform(0, 1, paper.n))
    strength = plant.area * plant.effective_stress(None)
    op = step.step_operator(plant.mass, plant.stiffness, plant.viscosity,
                            step_matrices=step_matrices)
    starts_seen = []
    lcp = step._lcp
    monkeypatch.setattr(step, "_lcp", lambda factors, free, bound, lam, active, rhs:
                        starts_seen.append(active) or lcp(factors, free, bound, lam, active,
                                                          rhs))

    def evaluate(scale, starts=None):
        starts_seen.clear()
        return step.theta_step(op, 0.1, 1.0, d_star, u0, np.zeros(paper.n),
                               np.zeros(paper.n, np.int8), None, plant.friction,
                               scale * strength, exact_slip=False, starts=starts)

    first = evaluate(1.0)
    assert not first.exact and first.starts.frozen is not None
    predictor, frozen = first.starts.predictor[0], first.starts.frozen[0]
    assert np.count_nonzero(predictor != frozen) > 0  # the two LCPs' sets differ
    second = evaluate(1.0 + 1e-6, first.starts)
    np.testing.assert_array_equal(starts_seen[0], predictor)
    np.testing.assert_array_equal(starts_seen[-1], frozen)
    cold = evaluate(1.0 + 1e-6)
    np.testing.assert_array_equal(second.modes, cold.modes)
    np.testing.assert_allclose(second.v, cold.v, rtol=0, atol=1e-9 * np.abs(cold.v).max())
    np.testing.assert_allclose(second.impulse, cold.impulse, rtol=0,
                               atol=1e-9 * np.abs(cold.impulse).max())


def test_the_joint_newton_passes_each_evaluation_the_last_ones_starts(paper, monkeypatch):
    """Two days of the observer-fed loop: every evaluation of a step after the first gives
    the plant's and the observer's steps the previous evaluation's ``LCPStarts``."""
    from sim import controllers
    from sim.timestepping import joint

    calls = {"plant": [], "observer": []}

    def recording(name, step_function):
        def wrapped(*args, **kwargs):
            out = step_function(*args, **kwargs)
            calls[name].append((kwargs.get("starts"), out.starts))
            return out
        return wrapped

    monkeypatch.setattr(joint, "theta_step", recording("plant", joint.theta_step))
    monkeypatch.setattr(controllers, "theta_step", recording("observer",
                                                             controllers.theta_step))
    loop = build_closed_loop(paper, "actuated", observer=True)
    res = integrate(loop.plant, (0.0, 2 * DAY), loop.initial_state, controller=loop.controller,
                    rtol=1e-3, atol=ATOL, h0=1.0, h_max=2e4)
    assert res.status == "success"
    for name, seen in calls.items():
        passed = [(given, earlier) for (given, _), (_, earlier) in zip(seen[1:], seen[:-1],
                                                                      strict=True)
                  if given is not None]
        assert len(passed) > len(seen) / 2, name  # the joint Newton's later evaluations
        assert all(given is earlier for given, earlier in passed), name


class _Identity:
    """A products stub of size n whose blocks are a multiple of the identity (2 for W,
    3 for What), for the block cache's bookkeeping."""

    def __init__(self, n):
        self.n, self.key = n, "h"

    def block(self, idx, inverse):
        return (3.0 if inverse else 2.0) * np.eye(idx.size)


def test_block_factors_keep_sixteen_direct_blocks_at_small_n():
    """At n = 400 a quarter of an n x n array holds one block of 200 elements; the floor
    keeps 16 of the largest direct blocks (min(12 sqrt(n), n / 2) = 200 elements)."""
    assert lcp_operator.direct_size(400) == 240
    assert BlockFactors(400).max_bytes == 16 * 8 * 200**2 == lcp_operator.block_floor_bytes(400)
    assert BlockFactors(10_000).max_bytes == 2 * 10_000**2  # the quarter array above n = 9216


def test_block_factors_keep_w_and_what_apart_within_their_bytes():
    n = 10_000
    factors = BlockFactors(n)
    products = _Identity(n)
    small, large = np.arange(50), np.arange(1500)
    np.testing.assert_allclose(factors.solve(products, small, False, np.ones(50)), 0.5)
    np.testing.assert_allclose(factors.solve(products, small, True, np.ones(50)), 1 / 3)
    np.testing.assert_allclose(factors.solve(products, small, False, np.ones(50)), 0.5)
    assert factors.factorisations == 2
    tight = BlockFactors(n, max_bytes=8 * 1500**2)  # room for the large block only
    tight.solve(products, small, False, np.ones(50))
    tight.solve(products, large, False, np.ones(1500))
    tight.solve(products, large, False, np.ones(1500))
    assert tight._bytes <= tight.max_bytes and len(tight._entries) == 1
    assert tight.factorisations == 2


@pytest.mark.parametrize("skew", [0.0, 0.05])
def test_a_revisited_set_starts_from_its_earlier_solutions(skew):
    """``SetSolutions``: a right-hand side in the span of a set's earlier ones is solved
    without an iteration (one product checks it), one outside it by the Krylov method from the
    projection; another set or the other operator side does not see them."""
    W, _, _, _ = _problem(4, 60, skew)
    products = DenseProducts(W)
    idx = np.arange(5, 45)
    block = W[np.ix_(idx, idx)]
    rng = np.random.default_rng(2)
    r1, r2, r3 = rng.standard_normal((3, idx.size))
    with mock.patch.object(lcp_operator, "direct_size", lambda n: -1):
        solve = lcp_operator._block_solve
        for r in (r1, r2):
            x, its = solve(products, idx, False, r, None)
            assert its > 2
        x, its = solve(products, idx, False, 0.3 * r1 - 2.0 * r2, None)
        assert its == 0
        np.testing.assert_allclose(block @ x, 0.3 * r1 - 2.0 * r2, rtol=0,
                                   atol=1e-11 * np.abs(r1).max())
        x, its = solve(products, idx, False, r1 + 1e-3 * r3, None)
        assert 0 < its
        np.testing.assert_allclose(block @ x, r1 + 1e-3 * r3, rtol=0,
                                   atol=1e-11 * np.abs(r1).max())
        assert solve(products, idx, True, r1, None)[1] > 0
        assert solve(products, idx[1:], False, r1[1:], None)[1] > 0


def test_krylov_from_a_start_solves_for_the_correction():
    A = np.diag(np.linspace(1.0, 50.0, 40))
    rhs = np.ones(40)
    exact = rhs / np.diag(A)
    x, its, product = krylov_solve(lambda x: A @ x, rhs, x0=exact)
    assert its == 0 and x is not None
    np.testing.assert_array_equal(product, A @ exact)
    x, its, product = krylov_solve(lambda x: A @ x, rhs, x0=exact * (1 + 1e-6))
    assert 0 < its < krylov_solve(lambda x: A @ x, rhs).iterations  # the correction's rtol
    assert np.linalg.norm(rhs - A @ x) <= 1e-12 * np.linalg.norm(rhs) * 1.01
    np.testing.assert_allclose(product, A @ x, rtol=1e-15)
    # a correction's right-hand side measured against the equations it corrects (scale)
    small = 1e-3 * rhs
    x, its, _ = krylov_solve(lambda x: A @ x, small, scale=1e14 * np.linalg.norm(small))
    assert its == 0 and not np.any(x)
    x, its, _ = krylov_solve(lambda x: A @ x, small, scale=1e3 * np.linalg.norm(small))
    assert 0 < its < krylov_solve(lambda x: A @ x, small).iterations
    assert np.linalg.norm(small - A @ x) <= 1e-9 * np.linalg.norm(small)


class _InexactBlocks(DenseProducts):
    """Blocks off by a relative 1e-7: a direct solve then misses the KKT conditions by about
    that much, which the fresh product must see."""

    def block(self, idx, inverse):
        return super().block(idx, inverse) * (1.0 + 1e-7)


def test_a_solution_missing_the_criterion_is_failed_not_solved():
    W, b, lo, hi = _problem(11, 30, 0.0)
    res = solve_operator_lcp(_InexactBlocks(W), b, lo, hi)
    assert res.status == "failed" and 1e-9 < res.residual < 1e-5
    assert solve_operator_lcp(_InexactBlocks(W), b, lo, hi, tol=1e-5).solved
    b[3] = np.nan
    result = solve_operator_lcp(DenseProducts(W), b, lo, hi)
    assert result.status == "failed" and result.residual == np.inf
    with pytest.raises(ValueError, match="b: expected finite entries, element 3 is nan"):
        solve_box_lcp(W, b, lo, hi)


def test_minres_on_a_singular_system_raises():
    A = np.diag([1.0, 0.0, 2.0])
    with pytest.raises(KrylovFailure, match="minres"):
        krylov_solve(lambda x: A @ x, np.ones(3), kind="minres")


def test_the_modal_check_covers_every_row_block():
    """A damping that does not commute with K, perturbed only in rows and columns beyond the
    first row block of the check: the products are refused (and the dense operator keeps its
    plain inverse).  (The perturbation also moves every gamma, so a check of the first block
    alone would see it too: that mutation is not told apart.)"""
    from sim.timestepping.step import StepOperator

    n = 1100
    rng = np.random.default_rng(5)
    A = rng.standard_normal((n, n)) / np.sqrt(n)
    K = A @ A.T + np.eye(n)
    lam, V = np.linalg.eigh(K)
    D = (V * np.sqrt(lam)) @ V.T
    D = 0.5 * (D + D.T)
    D[1050, 1060] = D[1060, 1050] = D[1050, 1060] + 1e-3
    M = np.eye(n)
    with pytest.raises(ValueError, match="krylov"):
        step_operator(M, K, D, step_matrices="krylov")
    assert StepOperator(M, K, D).modal is None


def test_modal_rows_are_the_basis_rows_kept_within_their_bytes():
    from sim.timestepping.products import ModalRows

    V = np.arange(100.0 * 100).reshape(100, 100)
    rows = ModalRows(V)  # half of V's bytes: 50 rows
    for idx in (np.arange(30), np.arange(10, 40), np.arange(60, 90), np.arange(80)):
        np.testing.assert_array_equal(rows(idx), V[idx])
        assert rows._bytes <= rows.max_bytes == 0.5 * V.nbytes
    assert len(rows._kept) == 1 and rows(np.arange(60, 90)) is rows(np.arange(60, 90))
    assert rows(np.arange(80)) is not rows(np.arange(80))  # above the budget: not kept


def test_modal_rows_write_into_idle_buffers_and_never_into_rows_in_use():
    """Gathers reuse the memory of rows nobody holds (evicted, no view or closure left) and
    leave every array, view or closure a caller still holds as it was; the buffers stay
    within ``pool_bytes``, and a gather that finds no room returns a new array."""
    from sim.timestepping.products import ModalRows

    rng = np.random.default_rng(3)
    V = rng.standard_normal((400, 40))
    rows = ModalRows(V)  # kept: 200 rows; pool: 400 rows

    def subset(k):
        return np.sort(rng.choice(400, k, replace=False))

    s1, s2, s3, s4 = subset(100), subset(100), subset(100), subset(90)
    first = rows(s1).ctypes.data
    rows(s2)
    rows(s3)  # evicts s1, whose buffer nobody holds now
    r4 = rows(s4)
    assert r4.ctypes.data == first  # written into s1's buffer
    np.testing.assert_array_equal(r4, V[s4])

    s5 = subset(60)
    view = rows(s5)[:, :5]  # only a view of the rows is held
    held = rows(s2)
    product = (lambda rows_: (lambda x: rows_ @ x))(rows(s3))  # a closure on s3's rows
    for k in (30, 80, 120, 150, 95, 60, 180, 40, 110):
        s = subset(k)
        np.testing.assert_array_equal(rows(s), V[s])
        assert sum(buf.rows.nbytes for buf in rows._buffers) <= rows.pool_bytes
    np.testing.assert_array_equal(view, V[s5][:, :5])
    np.testing.assert_array_equal(held, V[s2])
    x = rng.standard_normal(40)
    np.testing.assert_array_equal(product(x), V[s3] @ x)

    sets = [subset(k) for k in (150, 150, 160)]
    hold = [rows(s) for s in sets]  # the pool's room taken by rows in use
    assert all(np.array_equal(h, V[s]) for h, s in zip(hold, sets, strict=True))
    assert not any(np.shares_memory(hold[-1], buf.rows) for buf in rows._buffers)  # a new array
    assert sum(buf.rows.nbytes for buf in rows._buffers) <= rows.pool_bytes
