"""Block inverses of ``sim.lcp.FactorCache`` obtained by updating a kept block."""

from __future__ import annotations

import numpy as np
import pytest

from sim.lcp import _UPDATE_MIN, FactorCache


def _spd(n: int, seed: int) -> np.ndarray:
    A = np.random.default_rng(seed).standard_normal((n, n))
    return A @ A.T / n + np.eye(n)


@pytest.mark.parametrize("with_inverse", [False, True])
def test_updated_blocks_are_the_inverses(with_inverse: bool) -> None:
    n = 4 * _UPDATE_MIN
    W = _spd(n, 0)
    cache = FactorCache(W, inverse=np.linalg.inv(W) if with_inverse else None)
    rng = np.random.default_rng(1)
    state = np.where(rng.random(n) < 0.7, 1, 0).astype(np.int64)
    if with_inverse:  # the primal form inverts the block at a bound: make it the smaller one
        state = 1 - state
    cache.block_inverse(state)
    for step in range(20):  # a chain of updates: drop some entries, add others
        flip = rng.choice(n, size=1 + step % 5, replace=False)
        state[flip] = 1 - state[flip]
        inverse, primal = cache.block_inverse(state)
        free = state == 0
        idx = np.flatnonzero(~free if primal else free)
        source = cache.inverse if primal else W
        block = source[np.ix_(idx, idx)]
        assert np.max(np.abs(inverse @ block - np.eye(idx.size))) < 1e-10
    assert any(entry[3] > 0 for entry in cache._entries.values())  # updates were used


def test_small_blocks_are_inverted() -> None:
    n = _UPDATE_MIN
    cache = FactorCache(_spd(n, 2))
    state = np.zeros(n, dtype=np.int64)
    state[:3] = 1
    cache.block_inverse(state)
    state[3] = 1
    cache.block_inverse(state)
    assert all(entry[3] == 0 for entry in cache._entries.values())


def test_symmetry_test_is_exact() -> None:
    """``FactorCache`` takes W as symmetric exactly when W == W^T bit for bit (a NaN or one
    last-bit asymmetry makes it the general case), unless the caller states it."""
    W = _spd(9, 3)
    W = 0.5 * (W + W.T)
    assert FactorCache(W).symmetric
    for i, j in ((8, 0), (0, 8), (5, 4)):
        bent = W.copy()
        bent[i, j] = np.nextafter(bent[i, j], np.inf)
        assert not FactorCache(bent).symmetric
    nan = W.copy()
    nan[2, 2] = np.nan
    assert not FactorCache(nan).symmetric
    assert not FactorCache(W, symmetric=False).symmetric


@pytest.mark.parametrize("symmetric", [True, False])
def test_dual_round_by_products_is_the_same_round(symmetric: bool) -> None:
    """The dual round of large LCPs by BLAS products (``products=True``) gives the multipliers,
    w and the new active set of the loop form, to rounding."""
    from sim.lcp import _EMPTY, _cached_round

    n = 240
    rng = np.random.default_rng(9)
    W = _spd(n, 4)
    if not symmetric:
        W = W + 0.05 * np.triu(rng.standard_normal((n, n)), 1) / np.sqrt(n)
    b = rng.standard_normal(n)
    lo, hi = -np.full(n, 0.4), np.full(n, 0.4)
    state = rng.choice([-1, 0, 1], size=n).astype(np.int64)
    free = np.flatnonzero(state == 0)
    inv = np.linalg.inv(W[np.ix_(free, free)])
    lam0 = rng.standard_normal(n)
    out = []
    for products in (False, True):
        lam, st = lam0.copy(), state.copy()
        changed, w = _cached_round(W, _EMPTY, b, b, lo, hi, lam, st, np.diag(W).copy(), inv,
                                   False, symmetric, products)
        out.append((changed, w, lam, st))
    (c0, w0, l0, s0), (c1, w1, l1, s1) = out
    assert c0 == c1
    np.testing.assert_array_equal(s0, s1)
    np.testing.assert_allclose(l1, l0, rtol=0, atol=1e-12 * np.max(np.abs(l0)))
    np.testing.assert_allclose(w1, w0, rtol=0, atol=1e-12 * np.max(np.abs(w0)))
    # the free set solved: w_F = (W lam + b)_F = 0 with lam of the solve (before the update)
    assert np.max(np.abs(w1[free])) <= 1e-12 * np.max(np.abs(w0))
