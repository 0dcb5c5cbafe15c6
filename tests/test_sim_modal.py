"""The modal form of the theta step's W (``sim.timestepping.step.StepOperator``)."""

from __future__ import annotations

import numpy as np
import pytest

from sim.timestepping.step import MODAL_MIN_N, StepOperator


def _structured(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M = m I, K SPD, D = 2 zeta sqrt(m) K^(1/2) (the fault generator's modal damping)."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    K = A @ A.T + n * np.eye(n)
    lam, V = np.linalg.eigh(K)
    m = 7.5e6
    D = 2.0 * 0.1 * np.sqrt(m) * (V * np.sqrt(lam)) @ V.T
    return m * np.eye(n), K, 0.5 * (D + D.T)


@pytest.mark.parametrize("h", [1e-3, 1.0, 2e4])
def test_modal_w_is_the_inverse(h: float) -> None:
    M, K, D = _structured(MODAL_MIN_N)
    op = StepOperator(M, K, D)
    assert op.modal is not None
    W, what, _ = op.entry(h, 1.0)
    assert np.array_equal(W, W.T)
    np.testing.assert_allclose(W @ what, np.eye(M.shape[0]), atol=1e-11)


def test_low_rank_damping_by_woodbury() -> None:
    n = MODAL_MIN_N
    M, K, D = _structured(n, seed=1)
    U = np.full((n, 1), 1e8 * 7.5e6)
    V = np.full((1, n), 1.0 / n)
    op = StepOperator(M, K, D, damping_update=(U, V))
    assert op.modal is not None
    np.testing.assert_array_equal(op.damping, D + U @ V)
    for h in (1e-3, 1.0, 2e4):
        W, what, _ = op.entry(h, 1.0)
        # as accurate as an inverse of the (ill-conditioned: lambda2 = 1e8) What
        ref = np.linalg.inv(what)
        eye = np.eye(n)
        assert np.max(np.abs(W @ what - eye)) <= 10.0 * np.max(np.abs(ref @ what - eye)) + 1e-12


def test_plain_inverse_without_the_structure() -> None:
    n = MODAL_MIN_N
    M, K, D = _structured(n, seed=2)
    rng = np.random.default_rng(3)
    B = rng.standard_normal((n, n))
    assert StepOperator(M, K, D + 1e3 * (B + B.T)).modal is None  # D does not commute with K
    assert StepOperator(M[:-1, :-1], K[:-1, :-1], D[:-1, :-1]).modal is None  # small n
    mass = M.copy()
    mass[0, 0] *= 2.0  # a diagonal M that is not scalar: D~ no longer a function of K~
    op = StepOperator(mass, K, D)
    assert op.modal is None
    W, what, _ = op.entry(1.0, 1.0)
    np.testing.assert_allclose(W @ what, np.eye(n), atol=1e-11)


def _dense_w(M: np.ndarray, D: np.ndarray, K: np.ndarray, h: float, theta: float) -> np.ndarray:
    """The step matrix by its formula: (M + theta h D + theta^2 h^2 K)^{-1}."""
    return np.linalg.inv(M + theta * h * D + theta**2 * h**2 * K)


@pytest.mark.parametrize("observer_first", [False, True])
def test_shared_modal_w_of_plant_and_observer(observer_first: bool) -> None:
    """Two operators on the same (M, K, D), one with the observer's low-rank damping: they
    share one modal product per step size, and each W is still the inverse of its own What
    (the shared product is not changed by the other operator's Woodbury term)."""
    n = MODAL_MIN_N
    M, K, D = _structured(n, seed=4)
    U = np.linspace(1.0, 2.0, 2 * n).reshape(n, 2) * 1e5
    V = np.linspace(-1.0, 1.0, 2 * n).reshape(2, n) / n
    plant = StepOperator(M, K, D)
    observer = StepOperator(M.copy(), K.copy(), D.copy(), damping_update=(U, V))
    assert plant.modal is observer.modal  # one basis for equal matrices
    for h, theta in ((1.0, 1.0), (2e4, 1.0), (3.0, 0.5), (2e4, 1.0)):
        order = (observer, plant) if observer_first else (plant, observer)
        got = {id(op): op.entry(h, theta)[0] for op in order}
        for op, damping in ((plant, D), (observer, D + U @ V)):
            ref = _dense_w(M, damping, K, h, theta)
            scale = np.max(np.abs(ref))
            assert np.max(np.abs(got[id(op)] - ref)) <= 1e-9 * scale, (h, theta)
        assert np.array_equal(got[id(plant)], got[id(plant)].T)


def test_operators_on_other_matrices_do_not_share() -> None:
    """The shared product is keyed by the matrices: another K at the same step size gets its
    own W."""
    n = MODAL_MIN_N
    M, K, D = _structured(n, seed=5)
    M2, K2, D2 = _structured(n, seed=6)
    first, second = StepOperator(M, K, D), StepOperator(M2, K2, D2)
    for op, (m, k, d) in ((first, (M, K, D)), (second, (M2, K2, D2))):
        W = op.entry(10.0, 1.0)[0]
        ref = _dense_w(m, d, k, 10.0, 1.0)
        assert np.max(np.abs(W - ref)) <= 1e-9 * np.max(np.abs(ref))


@pytest.mark.parametrize("n", [5, MODAL_MIN_N])
def test_right_hand_side_terms_against_the_formula(n: int) -> None:
    """``mass_times`` is M v (also for a non-diagonal M) and ``damping_times`` is
    (D + theta h K) v, the G of the step's right-hand side, for theta < 1."""
    M, K, D = _structured(n, seed=7)
    v = np.random.default_rng(8).standard_normal(n)
    op = StepOperator(M, K, D)
    np.testing.assert_array_equal(op.mass_times(v), M @ v)
    full = M + 0.01 * np.ones((n, n)) / n
    np.testing.assert_allclose(StepOperator(full, K, D).mass_times(v), full @ v, rtol=1e-14)
    h, theta = 7.0, 0.5
    G = D + theta * h * K
    np.testing.assert_allclose(op.damping_times(h, theta, v), G @ v,
                               rtol=1e-12, atol=1e-12 * np.max(np.abs(G @ v)))
