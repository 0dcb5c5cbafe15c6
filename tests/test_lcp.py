"""Box LCP solver against exact enumeration (small) and bounded least squares (n = 100)."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear

import sim.lcp
from sim.lcp import _kkt_residual, solve_box_lcp


def enumerate_box_lcp(W, b, lo, hi):
    """The unique solution by trying every (lower, free, upper) assignment."""
    n = b.size
    for state in itertools.product((-1, 0, 1), repeat=n):
        state = np.array(state)
        lam = np.where(state == -1, lo, np.where(state == 1, hi, 0.0))
        free = state == 0
        if free.any():
            lam[free] = np.linalg.solve(W[np.ix_(free, free)],
                                        -b[free] - W[np.ix_(free, ~free)] @ lam[~free])
        w = W @ lam + b
        tol = 1e-10 * (1 + np.abs(b).max())
        if (np.all(lam >= lo - tol) and np.all(lam <= hi + tol)
                and np.all(w[state == -1] >= -tol) and np.all(w[state == 1] <= tol)):
            return lam
    raise AssertionError("no solution found by enumeration")


@st.composite
def spd_problems(draw):
    n = draw(st.integers(1, 5))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    W = A @ A.T + draw(st.floats(1e-3, 1.0)) * np.eye(n)
    b = rng.normal(size=n) * draw(st.floats(0.1, 10.0))
    lo = -rng.uniform(0.0, 2.0, n)
    hi = rng.uniform(0.0, 2.0, n)
    fixed = rng.random(n) < 0.15
    hi[fixed] = lo[fixed] = 0.0
    return W, b, lo, hi


@settings(max_examples=150, deadline=None)
@given(spd_problems())
def test_matches_enumeration(problem):
    W, b, lo, hi = problem
    res = solve_box_lcp(W, b, lo, hi)
    assert res.solved
    ref = enumerate_box_lcp(W, b, lo, hi)
    scale = 1.0 + np.abs(ref).max()
    np.testing.assert_allclose(res.lam, ref, atol=1e-9 * scale * np.linalg.cond(W))
    assert res.residual < 1e-12


def test_n100_matches_bounded_least_squares_and_is_exact():
    rng = np.random.default_rng(7)
    n = 100
    A = rng.normal(size=(n, n))
    W = A @ A.T / n + 0.05 * np.eye(n)
    b = rng.normal(size=n)
    lo, hi = -0.3 * np.ones(n), 0.3 * np.ones(n)
    res = solve_box_lcp(W, b, lo, hi)
    assert res.solved and res.residual < 1e-13
    # min 1/2 l^T W l + b^T l = min 1/2 |R l + R^{-T} b|^2 with W = R^T R
    R = np.linalg.cholesky(W).T
    ref = lsq_linear(R, -np.linalg.solve(R.T, b), bounds=(lo, hi), method="bvls",
                     tol=1e-15).x
    np.testing.assert_allclose(res.lam, ref, atol=1e-8)
    free = res.active == 0
    assert 0 < free.sum() < n
    # exact to rounding on the free set, not to an iteration tolerance
    assert np.max(np.abs(res.w[free])) < 1e-13


def test_warm_start_and_unbounded_entries():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6))
    W = A @ A.T + np.eye(6)
    b = rng.normal(size=6)
    lo = np.array([-np.inf, -1, -1, -1, -1, -1.0])
    hi = np.array([np.inf, 1, 1, 1, 1, 1.0])
    cold = solve_box_lcp(W, b, lo, hi)
    warm = solve_box_lcp(W, b, lo, hi, x0=cold.lam, max_sweeps=0)
    np.testing.assert_allclose(warm.lam, cold.lam, atol=1e-14)
    assert warm.iterations <= 1
    assert cold.w[0] == pytest.approx(0.0, abs=1e-13)   # an unbounded entry is always free


def test_nonsymmetric_positive_definite():
    rng = np.random.default_rng(11)
    n = 6
    A = rng.normal(size=(n, n))
    W = A @ A.T + n * np.eye(n) + 0.5 * np.outer(np.ones(n), rng.normal(size=n))
    b = rng.normal(size=n) * 5
    lo, hi = -np.ones(n), np.ones(n)
    res = solve_box_lcp(W, b, lo, hi)
    assert res.solved
    np.testing.assert_allclose(res.lam, enumerate_box_lcp(W, b, lo, hi), atol=1e-10)


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="lo, hi"):
        solve_box_lcp(np.eye(2), np.zeros(2), [1.0, 0.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="W:"):
        solve_box_lcp(np.eye(3), np.zeros(2), -1.0, 1.0)


# --- the safety net: the KKT residual that decides "solved" ------------------------------

def free_set_problem():
    """Three impulses with an interior solution on entries 0 and 2 (their w = 0 exactly in
    exact arithmetic) and entry 1 at its upper bound."""
    W = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.25], [0.0, 0.25, 1.5]])
    b = np.array([0.3, -4.0, -0.2])
    lo, hi = -np.ones(3), np.ones(3)
    return W, b, lo, hi


@pytest.mark.parametrize("delta", [1e-3, 1e-6, -1e-4])
def test_residual_rejects_a_solution_perturbed_on_the_free_set(delta):
    """Moving a free impulse by delta (inside its box) leaves w_0 = W_00 delta != 0 on the
    free set: the residual must report exactly that, scaled, and far above the tolerance."""
    W, b, lo, hi = free_set_problem()
    res = solve_box_lcp(W, b, lo, hi)
    assert res.solved and list(res.active) == [0, 1, 0]
    bad = res.lam.copy()
    bad[0] += delta
    assert lo[0] < bad[0] < hi[0]
    w = W @ bad + b
    scale = max(np.max(np.abs(b)), np.max(np.abs(W @ bad)))
    residual = _kkt_residual(W, b, lo, hi, bad, w)
    assert residual == pytest.approx(abs(W[0, 0] * delta) / scale, rel=1e-6)
    assert residual > 100 * 1e-9                       # the default tolerance is 1e-9


def test_a_finisher_returning_a_wrong_free_value_is_reported_failed(monkeypatch):
    """If both finishers returned the perturbed answer, solve_box_lcp must say "failed"."""
    W, b, lo, hi = free_set_problem()
    good = solve_box_lcp(W, b, lo, hi).lam
    bad = good + np.array([1e-3, 0.0, 0.0])

    def wrong_finish(cache, b_, lo_, hi_, lam, state, *args):
        lam[:] = bad
        state[:] = [0, 1, 0]
        return 1, W @ lam + b_

    def wrong_primal(W_, b_, lo_, hi_, lam, state, max_iter):
        lam[:] = bad
        return 1

    monkeypatch.setattr(sim.lcp, "_finish", wrong_finish)
    monkeypatch.setattr(sim.lcp, "_primal_active_set", wrong_primal)
    res = solve_box_lcp(W, b, lo, hi, max_sweeps=0)
    assert res.status == "failed" and res.residual > 1e-6


def test_large_free_sets_use_the_cholesky_inverse_and_stay_exact(monkeypatch):
    """A free set of >= 512 entries of a symmetric W is inverted through dpotrf + dpotri: the
    same solution as with numpy's inverse, exact to rounding on the free set (KKT), the kept
    block equal to numpy's inverse to rounding; an indefinite block falls back to it."""
    rng = np.random.default_rng(11)
    n = 900
    A = rng.normal(size=(n, n))
    W = A @ A.T / n + 0.05 * np.eye(n)
    b = rng.normal(size=n)
    lo, hi = -4.0 * np.ones(n), 4.0 * np.ones(n)
    res = solve_box_lcp(W, b, lo, hi, factors=sim.lcp.FactorCache(W))
    free = res.active == 0
    assert res.solved and free.sum() >= sim.lcp._SPD_MIN and res.residual < 1e-13
    assert np.max(np.abs(res.w[free])) < 1e-12
    with monkeypatch.context() as patch:
        patch.setattr(sim.lcp, "_SPD_MIN", n + 1)
        plain = solve_box_lcp(W, b, lo, hi, factors=sim.lcp.FactorCache(W))
    np.testing.assert_array_equal(plain.active, res.active)
    np.testing.assert_allclose(res.lam, plain.lam, rtol=0, atol=1e-10)
    block = W[np.ix_(free, free)]
    inverse = sim.lcp._spd_inverse(block)
    np.testing.assert_array_equal(inverse, inverse.T)
    np.testing.assert_allclose(inverse @ block, np.eye(block.shape[0]), atol=1e-11)
    indefinite = np.array(block)
    indefinite[0, 0] = -10.0
    np.testing.assert_allclose(sim.lcp._spd_inverse(indefinite) @ indefinite,
                               np.eye(block.shape[0]), atol=1e-10)


def test_factor_cache_budget_grows_with_w():
    """The kept inverses' bound: 200 MB up to a 50 MB W, four W's beyond."""
    assert sim.lcp.FactorCache(np.eye(100)).max_bytes == sim.lcp.FACTOR_BYTES
    assert sim.lcp.FactorCache(np.eye(2500)).max_bytes == sim.lcp.FACTOR_BYTES
    big = sim.lcp.FactorCache(np.eye(3000))
    assert big.max_bytes == sim.lcp.FACTOR_W_MULTIPLE * 8 * 3000 * 3000
    assert sim.lcp.FactorCache(np.eye(3), max_bytes=1.0).max_bytes == 1.0


def test_large_blocks_are_updated_from_any_kept_block():
    """A block of >= 512 whose set differs from a kept one's in up to k / 8 entries (here 60
    of 640, more than the small blocks' 16) comes from a rank-60 update of it, equal to the
    fresh inverse to rounding; with the small blocks' rule it would be inverted afresh."""
    rng = np.random.default_rng(5)
    n = 800
    A = rng.normal(size=(n, n))
    W = A @ A.T / n + 0.1 * np.eye(n)
    cache = sim.lcp.FactorCache(W)
    state = np.zeros(n, dtype=np.int64)
    state[640:] = 1                           # free set: the first 640 entries
    first, _ = cache.block_inverse(state)
    for _ in range(3):                        # three more kept blocks, far from the next set
        scratch = np.zeros(n, dtype=np.int64)
        scratch[rng.choice(n, 300, replace=False)] = 1
        cache.block_inverse(scratch)
    moved = state.copy()
    moved[:30] = 1                            # 30 removed ...
    moved[640:670] = 0                        # ... and 30 added: d = 60 > 16
    before = cache.factorisations
    inverse, _ = cache.block_inverse(moved)
    free = np.flatnonzero(moved == 0)
    fresh = np.linalg.inv(W[np.ix_(free, free)])
    np.testing.assert_allclose(inverse, fresh, rtol=0, atol=1e-10 * np.abs(fresh).max())
    assert cache.factorisations == before + 1
    assert cache._entries[(moved == 0).tobytes()][3] == 1      # one generation: an update
    np.testing.assert_allclose(first, np.linalg.inv(W[:640, :640]), atol=1e-10)
